"""Cost of a gradient: `value_and_grad` of the tuning loss against the forward loss alone.

    python -m benchmarks.gradient [--smoke] [--batches 256 4096]

The loss of tuning.loss (paper mode, coupled inversion, 10 s trajectories), jitted, compile
excluded (reported), best of 3 calls with block_until_ready.
"""
from __future__ import annotations

import argparse
import sys

import jax
import numpy as np

import jaxemu as je
from tuning.batches import default_ranges, random_batch
from tuning.loss import LossConfig, batch_loss

from .common import timed, write_results


def measure(B: int, ranges) -> dict:
    batch = random_batch(jax.random.PRNGKey(0), B, ranges)
    p, g = je.paper_params(), je.default_gains("paper")
    n = je.n_steps_for(batch.tf, 0.01)
    loss = lambda g, b: batch_loss(g, b, p, LossConfig(), mode="paper", n_steps=n,
                                   options={"inversion": "coupled"})[0]
    fwd = jax.jit(loss)
    vg = jax.jit(jax.value_and_grad(loss))
    cf, tfwd, _ = timed(fwd, g, batch)
    cg, tgrad, _ = timed(vg, g, batch)
    return {"batch": B, "steps": n, "forward_s": tfwd, "value_and_grad_s": tgrad,
            "ratio": tgrad / tfwd, "compile_forward_s": cf - tfwd, "compile_grad_s": cg - tgrad}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.gradient",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--batches", type=int, nargs="+", default=[256, 4096])
    a = ap.parse_args(argv)
    ranges = default_ranges("paper")
    if a.smoke:
        from jaxemu import Ranges
        ranges, a.batches = Ranges(z0=(-1.0, -0.5), tf=(1.0, 1.0)), [4]
    rows = [measure(B, ranges) for B in a.batches]
    print(f"{'batch':>6} {'steps':>6} {'forward s':>10} {'value+grad s':>13} {'ratio':>6} "
          f"{'compile fwd s':>13} {'compile grad s':>14}")
    for r in rows:
        print(f"{r['batch']:>6} {r['steps']:>6} {r['forward_s']:>10.4f} {r['value_and_grad_s']:>13.4f} "
              f"{r['ratio']:>6.2f} {r['compile_forward_s']:>13.2f} {r['compile_grad_s']:>14.2f}")
    print("wrote", write_results("gradient", {"rows": rows}, a.smoke))
    return 0


if __name__ == "__main__":
    sys.exit(main())
