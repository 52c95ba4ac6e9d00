"""Peak memory of the gradient of a tracking loss as the horizon grows, with and without
rematerialised scan segments (`checkpoint=` of jaxemu.streaming_errors / simulate).

    python -m benchmarks.memory [--smoke] [--batch 256] [--horizons 1000 10000 100000]
    python -m benchmarks.memory --tuning-loss [--horizons 1000]

Each configuration runs in a fresh process: its peak resident memory (ru_maxrss, which
includes the ~0.3 GiB of the Python + JAX runtime) and XLA's own buffer estimate
(compiled.memory_analysis: arguments + outputs + temporaries) are recorded. A configuration
whose XLA estimate exceeds --max-run-gib is only analysed, not run.

`--tuning-loss` instead analyses the tuner's own gradient program (value_and_grad of
`tuning.loss.batch_loss`, feedback mode) with and without segments, planar (reference
spacecraft, batch 64) and 3-D (batch 16): tracing + lowering and compile seconds and XLA's
temporary buffers per trajectory-step, the figures behind `tuning.loss.REMAT_ABOVE`. It
compiles but does not run, so it has no smoke mode of its own.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time

from .common import write_results

GIB = 2**30


def one(H: int, B: int, block: int | None, run: bool) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np
    import jaxemu as je
    p, g = je.paper_params(), je.default_gains("feedback")
    z0 = jnp.asarray(np.linspace(-300.0, -30.0, B), jnp.float32)

    def loss(g, z0):
        tr = je.landing_trajectory(z0, 0.2 + 0 * z0, H * 0.01 + 0 * z0)
        e = jax.vmap(lambda t: je.streaming_errors(t, g, p, mode="feedback", n_steps=H,
                                                   checkpoint=block))(tr)
        return jnp.mean(e.mse_ez + e.mse_ephi / 1e-4)

    vg = jax.jit(jax.value_and_grad(loss))
    t0 = time.perf_counter()
    comp = vg.lower(g, z0).compile()
    compile_s = time.perf_counter() - t0
    ma = comp.memory_analysis()
    xla = (ma.argument_size_in_bytes + ma.output_size_in_bytes + ma.temp_size_in_bytes) / GIB
    out = {"horizon": H, "batch": B, "checkpoint": block, "xla_gib": xla,
           "compile_s": compile_s}
    if run:
        t0 = time.perf_counter()
        v, gr = comp(g, z0)
        jax.block_until_ready(gr)
        out["run_s"] = time.perf_counter() - t0
        out["finite"] = bool(np.isfinite(float(v)) and all(np.isfinite(np.asarray(gr))))
        out["peak_rss_gib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / GIB
    return out


def program(dims: int, B: int, H: int, block: int | None) -> dict:
    """The tuning loss's gradient program at batch B, horizon H, segment `block`: phases and
    XLA buffer sizes (not run)."""
    import jax
    import numpy as np
    import jaxemu as je
    from tuning.loss import LossConfig, batch_loss
    z0 = np.linspace(-30.0, -10.0, B)
    if dims == 3:
        tr = je.landing_trajectory_3d(z0, 0.2 + 0 * z0, -0.1 + 0 * z0, H * 0.01 + 0 * z0)
        g, opts = je.default_gains_3d("feedback"), {}
    else:
        tr = je.landing_trajectory(z0, 0.2 + 0 * z0, H * 0.01 + 0 * z0)
        g, opts = je.default_gains("feedback"), {"reference": "spacecraft"}
    p = je.paper_params()
    f = lambda g: batch_loss(g, tr, p, LossConfig(), mode="feedback", n_steps=H, options=opts,
                             checkpoint=block)[0]
    vg = jax.jit(jax.value_and_grad(f))
    t0 = time.perf_counter()
    low = vg.trace(g).lower()
    t1 = time.perf_counter()
    comp = low.compile()
    t2 = time.perf_counter()
    ma = comp.memory_analysis()
    return {"dims": dims, "batch": B, "horizon": H, "checkpoint": block,
            "trace_lower_s": t1 - t0, "compile_s": t2 - t1,
            "temp_mib": ma.temp_size_in_bytes / 2**20,
            "temp_bytes_per_trajectory_step": ma.temp_size_in_bytes / (B * H)}


def _tuning_loss_table(horizons, env) -> list:
    rows = []
    for H in horizons:
        for dims, B in ((2, 64), (3, 16)):
            for block in (None, int(math.ceil(math.sqrt(H)))):
                cmd = [sys.executable, "-m", "benchmarks.memory", "--program", str(dims),
                       str(B), str(H), str(block or 0)]
                r = json.loads(subprocess.run(cmd, capture_output=True, text=True, env=env,
                                              check=True).stdout.strip().splitlines()[-1])
                rows.append(r)
                print(f"{dims}-D batch {B:>3} horizon {H:>6} checkpoint {str(block):>5}  "
                      f"trace+lower {r['trace_lower_s']:5.1f} s  compile {r['compile_s']:5.1f} s  "
                      f"temporaries {r['temp_mib']:7.2f} MiB "
                      f"({r['temp_bytes_per_trajectory_step']:6.1f} B a trajectory-step)",
                      flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.memory",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--horizons", type=int, nargs="+", default=None,
                    help="default: 1000 10000 100000 (--tuning-loss: 1000)")
    ap.add_argument("--max-run-gib", type=float, default=6.0)
    ap.add_argument("--tuning-loss", action="store_true",
                    help="analyse the tuner's gradient program instead (see the docstring)")
    ap.add_argument("--one", nargs=3, metavar=("H", "BLOCK", "RUN"), help=argparse.SUPPRESS)
    ap.add_argument("--program", nargs=4, type=int, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.program:
        dims, B, H, block = a.program
        print(json.dumps(program(dims, B, H, block or None)))
        return 0
    if a.tuning_loss and a.smoke:
        ap.error("--tuning-loss has no smoke mode")
    env = {**os.environ, "PYTHONPATH": os.path.dirname(os.path.dirname(os.path.abspath(__file__)))}
    if a.tuning_loss:
        rows = _tuning_loss_table(a.horizons or [1000], env)
        print("wrote", write_results("memory_tuning_loss", {"rows": rows}, False))
        return 0
    if a.one:
        H, block, run = int(a.one[0]), int(a.one[1]) or None, a.one[2] == "1"
        print(json.dumps(one(H, a.batch, block, run)))
        return 0
    a.horizons = a.horizons or [1000, 10000, 100000]
    if a.smoke:
        a.horizons, a.batch = [200], 4
    rows = []
    for H in a.horizons:
        # smoke (CI): the checkpointed program alone, run at once (one process, one compile)
        for block in ((int(round(math.sqrt(H))),) if a.smoke else (None, int(round(math.sqrt(H))))):
            cmd = [sys.executable, "-m", "benchmarks.memory", "--batch", str(a.batch), "--one",
                   str(H), str(block or 0)]
            est = {"xla_gib": 0.0} if a.smoke else json.loads(subprocess.run(
                cmd + ["0"], capture_output=True, text=True, env=env,
                check=True).stdout.strip().splitlines()[-1])
            run = est["xla_gib"] <= a.max_run_gib
            r = (json.loads(subprocess.run(cmd + ["1"], capture_output=True, text=True, env=env,
                                           check=True).stdout.strip().splitlines()[-1])
                 if run else est)
            rows.append(r)
            pk = r.get("peak_rss_gib")
            print(f"horizon {H:>7}  checkpoint {str(block):>5}  XLA buffers {r['xla_gib']:8.3f} GiB  "
                  f"peak RSS {'%.3f GiB' % pk if pk else '(not run: estimate too large)':>12}  "
                  f"run {r.get('run_s', float('nan')):6.1f} s  compile {r['compile_s']:5.1f} s",
                  flush=True)
    print("wrote", write_results("memory", {"rows": rows, "batch": a.batch}, a.smoke))
    return 0


if __name__ == "__main__":
    sys.exit(main())
