"""3-D `simulate` against the planar one, one run: trajectory-steps per second and first-call
compile time (docs/3d.md, issue figures: 3-D >= 0.4x the planar rate at batch 64 and 4096,
compile <= 2x the planar's).

    python -m benchmarks.simulate3d [--smoke] [--batches 64 4096] [--mode feedback]
                                    [--reference desired]
    python -m benchmarks.simulate3d --elementwise     # ns per element of sin, cos, exp, tanh

Both are `jaxemu.simulate` with `observer=SaveMetrics()` (tracking errors only) on the same
batch of 10 s landings (1000 steps) of the default ranges, float32, the same stick law and
reference; the planar and 3-D programs alternate in the same process. The first call of each
(compile + run) is reported apart and excluded from the rates (best of 3, block_until_ready).
"""
from __future__ import annotations

import argparse
import sys

import jax
import jax.numpy as jnp
import numpy as np

import jaxemu as je

from .common import timed, write_results


def _cases(B, seed=0):
    r = np.random.default_rng(seed)
    return (r.uniform(-200.0, -50.0, B), r.uniform(-0.6, 0.6, B), r.uniform(-0.6, 0.6, B))


def rates(B, tf, mode, reference):
    z0, phi0, pitch0 = (jnp.asarray(a, jnp.float32) for a in _cases(B))
    p = je.paper_params()
    n = int(round(tf / 0.01))
    kw = dict(mode=mode, reference=reference, observer=je.SaveMetrics(), n_steps=n)
    if mode == "feedback":
        kw["inversion"] = "coupled"

    def planar(z0, phi0):
        tr = je.landing_trajectory(z0, phi0, jnp.full_like(z0, tf))
        return je.simulate(tr, je.default_gains(mode), p, **kw).max_ez

    def spatial(z0, phi0, pitch0):
        tr = je.landing_trajectory_3d(z0, phi0, pitch0, jnp.full_like(z0, tf))
        return je.simulate(tr, je.default_gains_3d(mode), p, **kw).max_ez

    f2, b2, _ = timed(jax.jit(planar), z0, phi0)
    f3, b3, _ = timed(jax.jit(spatial), z0, phi0, pitch0)
    return {"batch": B, "steps": n, "planar_rate": B * n / b2, "rate_3d": B * n / b3,
            "ratio": b2 / b3, "planar_first_s": f2, "first_3d_s": f3,
            "compile_ratio": (f3 - b3) / max(f2 - b2, 1e-9)}


def elementwise(n=4096 * 3, steps=1000):
    """ns per element of XLA's sin, cos, sin + cos, exp and tanh, each in a scan of `steps`
    steps over n float32 numbers (x <- x + 1e-3 f(x)); the `x / 2` row is the scan's own cost.
    Best of 5 after the compile run (docs/3d.md "Speed": where the 3-D step's time goes)."""
    x0 = jnp.asarray(np.random.default_rng(0).uniform(-0.6, 0.6, n), jnp.float32)
    fns = {"x / 2": lambda x: 0.5 * x, "sin": jnp.sin, "cos": jnp.cos,
           "sin + cos": lambda x: jnp.sin(x) + jnp.cos(x), "exp": jnp.exp, "tanh": jnp.tanh}
    rows = []
    for name, f in fns.items():
        body = lambda c, _, f=f: (c + 1e-3 * f(c), None)
        run = jax.jit(lambda a, body=body: jax.lax.scan(body, a, None, length=steps)[0])
        _, best, _ = timed(run, x0, repeat=5)
        rows.append({"function": name, "ns_per_element": best / (n * steps) * 1e9})
        print(f"{name:10s} {rows[-1]['ns_per_element']:6.2f} ns per element", flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks.simulate3d",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--smoke", action="store_true", help="batch 4, 0.5 s (CI)")
    ap.add_argument("--batches", type=int, nargs="+", default=[64, 4096])
    ap.add_argument("--mode", default="feedback", choices=je.MODES)
    ap.add_argument("--reference", default="desired", choices=je.REFERENCES)
    ap.add_argument("--elementwise", action="store_true",
                    help="only the cost per element of sin, cos, exp, tanh (float32)")
    a = ap.parse_args(argv)
    if a.elementwise:
        if a.smoke:
            ap.error("--elementwise has no smoke mode")
        print("wrote", write_results("simulate3d_elementwise", {"rows": elementwise()}, False))
        return 0
    if any(b < 1 for b in a.batches):
        ap.error("--batches: every batch must be >= 1")
    batches, tf = ([4], 0.5) if a.smoke else (a.batches, 10.0)
    rows = []
    for B in batches:
        r = rates(B, tf, a.mode, a.reference)
        rows.append(r)
        print(f"batch {B:6d}: planar {r['planar_rate']:.3e} steps/s, 3-D {r['rate_3d']:.3e} "
              f"steps/s, ratio {r['ratio']:.2f}x; first call planar {r['planar_first_s']:.1f} s,"
              f" 3-D {r['first_3d_s']:.1f} s (compile ratio {r['compile_ratio']:.2f}x)",
              flush=True)
    path = write_results("simulate3d", {"mode": a.mode, "reference": a.reference,
                                        "rows": rows}, a.smoke)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
