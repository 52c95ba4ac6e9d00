"""3-D `simulate` against the planar one, one run: trajectory-steps per second and first-call
compile time (docs/3d.md, issue figures: 3-D >= 0.4x the planar rate at batch 64 and 4096,
compile <= 2x the planar's).

    python -m benchmarks.simulate3d [--smoke] [--batches 64 4096] [--mode feedback]
                                    [--reference desired]
    python -m benchmarks.simulate3d --elementwise     # ns per element of sin, cos, exp, tanh
    python -m benchmarks.simulate3d --aot [--batches 64 4096]   # compile alone, fresh processes

Both are `jaxemu.simulate` with `observer=SaveMetrics()` (tracking errors only) on the same
batch of 10 s landings (1000 steps) of the default ranges, float32, the same stick law and
reference; the planar and 3-D programs alternate in the same process. The first call of each
(compile + run) is reported apart and excluded from the rates (best of 3, block_until_ready).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np

import jaxemu as je

from .common import timed, write_results


def _cases(B, seed=0):
    r = np.random.default_rng(seed)
    return (r.uniform(-200.0, -50.0, B), r.uniform(-0.6, 0.6, B), r.uniform(-0.6, 0.6, B))


def programs(B, tf, mode, reference):
    """{"planar": (fn, args), "3d": (fn, args)}: the two programs the benchmark compares."""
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

    return {"planar": (planar, (z0, phi0)), "3d": (spatial, (z0, phi0, pitch0))}


def rates(B, tf, mode, reference):
    progs = programs(B, tf, mode, reference)
    n = int(round(tf / 0.01))
    f2, b2, _ = timed(jax.jit(progs["planar"][0]), *progs["planar"][1])
    f3, b3, _ = timed(jax.jit(progs["3d"][0]), *progs["3d"][1])
    return {"batch": B, "steps": n, "planar_rate": B * n / b2, "rate_3d": B * n / b3,
            "ratio": b2 / b3, "planar_first_s": f2, "first_3d_s": f3,
            "compile_ratio": (f3 - b3) / max(f2 - b2, 1e-9)}


# One program's ahead-of-time tracing, lowering and XLA compile, in a fresh process (no warm
# caches): `jax.jit(fn).trace(*args)`, `.lower()`, `.compile()`, each timed.
_AOT_CHILD = r"""
import json, sys, time
import jax
from benchmarks.simulate3d import programs
B, which, mode, reference = int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4]
fn, args = programs(B, 10.0, mode, reference)[which]
t0 = time.perf_counter(); traced = jax.jit(fn).trace(*args)
t1 = time.perf_counter(); lowered = traced.lower()
t2 = time.perf_counter(); lowered.compile()
t3 = time.perf_counter()
print(json.dumps({"trace_s": t1 - t0, "lower_s": t2 - t1, "compile_s": t3 - t2}))
"""


def aot(B, mode, reference, repeat=2):
    """Tracing + lowering + compile seconds of the planar and the 3-D program at batch B (10 s
    landings), each the best of `repeat` fresh processes, and the 3-D / planar ratio of the sum."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    row = {"batch": B}
    for which in ("planar", "3d"):
        runs = [json.loads(subprocess.run(
            [sys.executable, "-c", _AOT_CHILD, str(B), which, mode, reference],
            capture_output=True, text=True, check=True, env={**os.environ, "PYTHONPATH": root},
        ).stdout.strip().splitlines()[-1]) for _ in range(repeat)]
        best = min(runs, key=lambda r: r["trace_s"] + r["lower_s"] + r["compile_s"])
        row[which] = {**best, "total_s": best["trace_s"] + best["lower_s"] + best["compile_s"]}
    row["ratio"] = row["3d"]["total_s"] / row["planar"]["total_s"]
    return row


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
    ap.add_argument("--aot", action="store_true",
                    help="only the tracing, lowering and compile time of both programs, each "
                         "in fresh processes (no run)")
    a = ap.parse_args(argv)
    for flag in ("aot", "elementwise"):
        if getattr(a, flag) and a.smoke:
            ap.error(f"--{flag} has no smoke mode")
    if (a.aot or not a.elementwise) and any(b < 1 for b in a.batches):   # --elementwise: none
        ap.error("--batches: every batch must be >= 1")
    if a.aot:
        rows = []
        for B in a.batches:
            r = aot(B, a.mode, a.reference)
            rows.append(r)
            print(f"batch {B:6d}: trace + lower + compile planar {r['planar']['total_s']:.2f} s "
                  f"(compile {r['planar']['compile_s']:.2f} s), 3-D {r['3d']['total_s']:.2f} s "
                  f"(compile {r['3d']['compile_s']:.2f} s): ratio {r['ratio']:.2f}x", flush=True)
        print("wrote", write_results("simulate3d_aot", {"mode": a.mode, "reference": a.reference,
                                                        "rows": rows}, False))
        return 0
    if a.elementwise:
        print("wrote", write_results("simulate3d_elementwise", {"rows": elementwise()}, False))
        return 0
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
