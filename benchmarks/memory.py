"""Peak memory of the gradient of a tracking loss as the horizon grows, with and without
rematerialised scan segments (`checkpoint=` of jaxemu.streaming_errors / simulate).

    python -m benchmarks.memory [--smoke] [--batch 256] [--horizons 1000 10000 100000]

Each configuration runs in a fresh process: its peak resident memory (ru_maxrss, which
includes the ~0.3 GiB of the Python + JAX runtime) and XLA's own buffer estimate
(compiled.memory_analysis: arguments + outputs + temporaries) are recorded. A configuration
whose XLA estimate exceeds --max-run-gib is only analysed, not run.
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.memory",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--horizons", type=int, nargs="+", default=[1000, 10000, 100000])
    ap.add_argument("--max-run-gib", type=float, default=6.0)
    ap.add_argument("--one", nargs=3, metavar=("H", "BLOCK", "RUN"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.one:
        H, block, run = int(a.one[0]), int(a.one[1]) or None, a.one[2] == "1"
        print(json.dumps(one(H, a.batch, block, run)))
        return 0
    if a.smoke:
        a.horizons, a.batch = [200], 4
    rows = []
    env = {**os.environ, "PYTHONPATH": os.path.dirname(os.path.dirname(os.path.abspath(__file__)))}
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
