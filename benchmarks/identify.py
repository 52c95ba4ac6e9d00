"""Wall time of one identification from flight logs (issue: 3 logs of 60 s at 50 Hz in under
60 s on a 2-core CPU, compile included; compile reported apart).

    python -m benchmarks.identify [--smoke] [--logs 3] [--seconds 60]

Synthesizes the logs (a helicopter 10 % off the paper's constants, the hover-hold pilot and
the default excitation, `jaxemu.analysis.excitation`), then runs `jaxemu.analysis.identification.identify`
twice in one process with a persistent XLA compilation cache in a fresh directory: the first
call compiles and runs, the second finds every program in the cache, so it times the solve
alone and first - second is the compile. The peer, measured in the same run, is one forward
evaluation of the output-error residuals at the prior (the cost unit of a solver step).
"""
from __future__ import annotations

import argparse
import tempfile
import time

import jax

from .campaign import cpu_model
from .common import write_results

TRUTH = {"act_a1": 1.1, "act_a0": 0.9, "act_b0": 0.92, "k_nl": 1.08, "z_w": 0.9, "y_v": 1.15,
         "k12": 0.93, "k13": 1.1}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.identify",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="2 logs of 10 s")
    ap.add_argument("--logs", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=60.0)
    a = ap.parse_args(argv)
    if a.smoke:
        a.logs, a.seconds = 2, 10.0
    cache = tempfile.mkdtemp(prefix="jaxemu-bench-xla-")
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    import jaxemu as je
    from jaxemu.analysis.excitation import synthesize_flight
    from jaxemu.analysis.identification import identify
    p0 = je.paper_params()
    truth = p0.replace(**{k: getattr(p0, k) * v for k, v in TRUTH.items()})
    logs = [synthesize_flight(truth, seconds=a.seconds, key=jax.random.PRNGKey(s),
                              name=f"flight{s}") for s in range(a.logs)]
    t0 = time.perf_counter()
    r1 = identify(logs, p0)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    r2 = identify(logs, p0)
    second = time.perf_counter() - t0
    err = {k: float(getattr(r2.params, k) / getattr(truth, k) - 1) for k in r2.free}
    row = {"cpu": cpu_model(), "logs": a.logs, "seconds_per_log": a.seconds,
           "first_call_s": first, "cached_call_s": second, "compile_s": first - second,
           "solver_steps": int(r2.steps), "relative_errors": err,
           "same_result": bool(all(float(getattr(r1.params, k)) == float(getattr(r2.params, k))
                                   for k in r2.free))}
    print(f"{a.logs} logs x {a.seconds:g} s on {row['cpu']}: first call {first:.1f} s "
          f"(compile and solve), cached {second:.1f} s (solve), compile ~{first - second:.1f} s;"
          f" {r2.steps} solver steps; worst relative error "
          f"{max(abs(v) for v in err.values()):.3g}")
    print("wrote", write_results("identify", row, a.smoke))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
