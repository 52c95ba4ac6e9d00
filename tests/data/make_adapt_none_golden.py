"""Writes adapt_none_golden.npz: run it at the commit before adaptation existed (50c77cc),
    git worktree add /tmp/wt 50c77cc && PYTHONPATH=/tmp/wt python tests/data/make_adapt_none_golden.py
so that tests/test_adaptation.py checks today's adapt="none" against that code."""
import os

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)
import jaxemu as je  # noqa: E402

P = je.paper_params()
G = je.Gains(0.06, 0.035, 0.01, 1.0, 0.2, 0.5, 0.0, 0.0)
traj = je.landing_trajectory(-150.0, 0.25, 18.0)
res = je.simulate(traj, G, P.replace(z_w=P.z_w * 1.1), model=P,
                  disturbance=je.GustsAndNoise(2.0, 0.2, 0.2), key=jax.random.PRNGKey(7),
                  mode="feedback", reference="spacecraft", inversion="coupled")
keys = ("z_h", "phi_h", "y_h", "z_s", "phi_s", "delta_coll", "delta_roll", "f1", "f2")
np.savez_compressed(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                 "adapt_none_golden.npz"),
                    **{k: np.asarray(getattr(res, k)) for k in keys})
