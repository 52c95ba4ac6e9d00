"""The fixed set of public calls whose float64 results must not change across a redesign.

`tests/data/golden_v1.npz` holds their results as written by commit 4af646f (the last commit
before the plug-point redesign, issue 16) with `python tests/golden_cases.py WRITE.npz`;
`tests/test_golden.py` recomputes them and compares (1e-12). Only public names and keyword
arguments are used, so the same file runs against both layouts. A later change may regenerate
a case only where it changes behaviour on purpose, and says which and why.
"""
from __future__ import annotations

import sys

import jax
import numpy as np

import jaxemu as je

TRAJ = dict(z0=-60.0, phi0=0.3, tf=3.0)


def _arrays(prefix: str, tree) -> dict:
    """Every array leaf of a NamedTuple result, under prefix.field."""
    out = {}
    for name, v in tree._asdict().items():
        if v is None:
            continue
        a = np.asarray(v)
        if a.dtype.kind in "biuf":
            out[f"{prefix}.{name}"] = a
    return out


def rollouts() -> dict:
    """3 modes x 2 inversions x 2 references along one trajectory."""
    traj = je.landing_trajectory(**TRAJ)
    p = je.paper_params()
    out = {}
    for mode in ("paper", "literal", "feedback"):
        for inv in ("linear", "coupled"):
            for ref in ("desired", "spacecraft"):
                r = je.simulate(traj, je.default_gains(mode), p, mode=mode, inversion=inv,
                                reference=ref)
                out.update(_arrays(f"{mode}-{inv}-{ref}", r))
    return out


def divert_position() -> dict:
    d = je.DivertLanding(z0=-40.0, tf=9.0, y1=6.0, t_div=1.0, phi0=0.1)
    r = je.simulate(d, je.default_gains("feedback"), je.paper_params(), mode="feedback",
                    reference="spacecraft", inversion="coupled", track="position")
    return _arrays("divert", r)


def adaptive() -> dict:
    traj = je.landing_trajectory(**TRAJ)
    p = je.paper_params()
    plant = p.replace(c_atm=p.c_atm * 0.97, z_w=p.z_w * 1.2)
    out = {}
    for adapt in ("parameters", "disturbance"):
        r = je.simulate(traj, je.default_gains("feedback"), plant, model=p, mode="feedback",
                        reference="spacecraft", inversion="coupled", adapt=adapt)
        out.update(_arrays(f"adapt-{adapt}", r))
    return out


def gusts() -> dict:
    traj = je.landing_trajectory(**TRAJ)
    dist = je.GustsAndNoise(tau=1.5, std_w=0.3, std_v=0.2, noise_h=0.01, noise_phi=0.002)
    r = je.simulate(traj, je.default_gains("feedback"), je.paper_params(), mode="feedback",
                    disturbance=dist, key=jax.random.PRNGKey(7))
    return _arrays("gusts", r)


def montecarlo() -> dict:
    res = je.monte_carlo(jax.random.PRNGKey(3), 64, je.default_gains("feedback"),
                         mode="feedback", chunk=64, warmup=False)
    out = {f"mc.metrics.{k}": np.asarray(v) for k, v in res.metrics.items()}
    out.update({f"mc.inputs.{k}": np.asarray(v) for k, v in res.inputs.items()})
    for k, v in res.summary.items():
        if isinstance(v, dict):
            for s, x in v.items():
                if isinstance(x, (int, float)):
                    out[f"mc.summary.{k}.{s}"] = np.asarray(x, float)
    return out


def tuner(tmp: str) -> dict:
    from tuning.config import TuneConfig
    from tuning.loop import tune
    cfg = TuneConfig(mode="feedback", steps=5, batch=8, checkpoint_every=100,
                     options={"reference": "spacecraft", "inversion": "coupled"})
    payload = tune(cfg, f"{tmp}/golden_gains.json", progress=False)
    g = payload["gains"]
    out = {f"tune.gains.{k}": np.asarray(v, float) for k, v in g.items()}
    out["tune.loss_history"] = np.asarray(payload["loss_history"], float)
    return out


def identification() -> dict:
    from jaxemu.analysis.excitation import Excitation, synthesize_flight
    p = je.paper_params()
    truth = p.replace(k12=p.k12 * 0.9, k13=p.k13 * 1.1, z_w=p.z_w * 1.2)
    log = synthesize_flight(truth, seconds=12.0, key=jax.random.PRNGKey(5),
                            excitation=Excitation(coll_prbs=0.03, chirp_amp=0.02, roll_prbs=0.02))
    r = je.identify([log], p, max_steps=30)
    out = {f"ident.{n}": np.asarray(float(getattr(r.params, n))) for n in r.free}
    out.update({f"ident.std.{n}": np.asarray(v) for n, v in r.std.items()})
    out["ident.correlation"] = np.asarray(r.correlation)
    return out


def all_cases(tmp: str) -> dict:
    out = {}
    for f in (rollouts, divert_position, adaptive, gusts, montecarlo, identification):
        out.update(f())
    out.update(tuner(tmp))
    return out


if __name__ == "__main__":
    import tempfile
    jax.config.update("jax_enable_x64", True)
    with tempfile.TemporaryDirectory() as d:
        res = all_cases(d)
    np.savez_compressed(sys.argv[1], **res)
    print(f"wrote {len(res)} arrays to {sys.argv[1]}")
