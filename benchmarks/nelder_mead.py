"""Gradient tuning vs derivative-free Nelder-Mead on the same loss from the same start.

    python -m benchmarks.nelder_mead [--smoke] [--steps N] [--batch B] [--maxfev M]

Both minimise the tuning loss over the same scaled gains theta (tuning.optim), paper mode with
the coupled inversion, on the same random batch. Reports loss evaluations and wall time for
Nelder-Mead to reach the gradient run's final loss (or its best within --maxfev).
"""
from __future__ import annotations

import argparse
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
import scipy.optimize

import jaxemu as je
from tuning import loop as T
from tuning.config import TuneConfig
from tuning.optim import (GuardState, curvature_scales, from_theta, guarded_step,
                          make_optimizer, to_theta)

from .common import write_results


# smoke mode (CI): the small paper-mode problem of tests/test_tuning.py (4 landings of 3 s,
# the same ranges and seed), whose curvature and value-and-grad programs the tests compile
# (its in-process `tune(_cfg(...))` runs keep the default curvature scales)
SMOKE_RANGES = dict(z0=(-25.0, -10.0), phi0=(-0.4, 0.4), tf=(3.0, 3.0))


def run(steps: int, batch: int, maxfev: int, smoke: bool) -> dict:
    extra = dict(ranges=je.Ranges(**SMOKE_RANGES), seed=3) if smoke else dict(seed=0)
    cfg = TuneConfig(mode="paper", steps=steps, batch=batch, options={"inversion": "coupled"},
                     **extra)
    params = je.paper_params()
    train = T.training_batch(cfg)
    st = T._static(cfg, train)
    start = je.default_gains(cfg.mode)
    diag = lambda v: T._hessian_diagonal(v, train, params, None, **st)
    curvature_scales(None, start, cfg.mode, diag_fn=diag)      # compile
    t0 = time.perf_counter()
    scales = curvature_scales(None, start, cfg.mode, diag_fn=diag)
    t_scales = time.perf_counter() - t0
    sc = jnp.asarray(scales, dtype=jnp.result_type(float))
    vg = T._objective(cfg, train, scales, params, None)
    fwd = jax.jit(lambda th: T._loss(from_theta(th, sc), train, params, None, **st)[0])
    theta0 = to_theta(start, scales)
    jax.block_until_ready(vg(theta0))
    jax.block_until_ready(fwd(theta0))           # compile both outside the timings

    opt = make_optimizer(cfg.lr, cfg.steps, cfg.clip)
    (l0, _), g0 = vg(theta0)
    state = GuardState(theta0, opt.init(theta0), l0, g0)
    t0 = time.perf_counter()
    for _ in range(steps):
        state, _ = guarded_step(opt, state, vg)
    t_grad = time.perf_counter() - t0 + t_scales
    target = float(state.loss)
    grad_evals = steps + 1

    evals, reached = {"n": 0, "at": None, "t": None, "best": float("inf")}, False
    t_nm0 = time.perf_counter()

    def f(x):
        v = float(fwd(je.Gains(*jnp.asarray(x, dtype=theta0.k_coll.dtype))))
        evals["n"] += 1
        v = v if np.isfinite(v) else 1e30
        evals["best"] = min(evals["best"], v)
        if evals["at"] is None and v <= target:
            evals["at"], evals["t"] = evals["n"], time.perf_counter() - t_nm0
        return v

    scipy.optimize.minimize(f, np.asarray(theta0, float), method="Nelder-Mead",
                            options={"maxfev": maxfev, "maxiter": maxfev, "xatol": 1e-10, "fatol": 0.0,
                                     "adaptive": True})
    t_nm = time.perf_counter() - t_nm0
    return {"config": {"mode": "paper", "inversion": "coupled", "batch": batch, "steps": steps,
                       "maxfev": maxfev},
            "start_loss": float(l0), "gradient": {"final_loss": target,
                                                   "value_and_grad_calls": grad_evals,
                                                   "hessian_diagonal_calls": 1,
                                                   "seconds": t_grad},
            "nelder_mead": {"evaluations_to_target": evals["at"],
                            "seconds_to_target": evals["t"], "evaluations": evals["n"],
                            "best_loss": evals["best"], "seconds": t_nm}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.nelder_mead", description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="tiny run for CI")
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--maxfev", type=int, default=5000)
    ap.add_argument("--float64", action="store_true",
                    help="double precision (float32 losses tie once the simplex is small)")
    a = ap.parse_args(argv)
    if a.float64:
        jax.config.update("jax_enable_x64", True)
    if a.smoke:
        a.steps, a.batch, a.maxfev = 3, 4, 30
    r = run(a.steps, a.batch, a.maxfev, a.smoke)
    g, nm = r["gradient"], r["nelder_mead"]
    print(f"start loss {r['start_loss']:.4g}; gradient run: final loss {g['final_loss']:.4g} after "
          f"{g['value_and_grad_calls']} value_and_grad calls (+1 Hessian diagonal), "
          f"{g['seconds']:.2f} s")
    if nm["evaluations_to_target"] is None:
        print(f"Nelder-Mead: did not reach {g['final_loss']:.4g} in {nm['evaluations']} evaluations "
              f"({nm['seconds']:.1f} s); best {nm['best_loss']:.4g}")
        ratio = None
    else:
        ratio = nm["evaluations_to_target"] / g["value_and_grad_calls"]
        print(f"Nelder-Mead: reached it after {nm['evaluations_to_target']} evaluations "
              f"({nm['seconds_to_target']:.1f} s)")
    r["evaluation_ratio"] = ratio
    print(f"ratio of evaluations (Nelder-Mead / gradient): "
          f"{'> %.1f' % (nm['evaluations'] / g['value_and_grad_calls']) if ratio is None else '%.1f' % ratio}")
    print("wrote", write_results("nelder_mead" + ("_float64" if a.float64 else ""), r, a.smoke))
    return 0


if __name__ == "__main__":
    sys.exit(main())
