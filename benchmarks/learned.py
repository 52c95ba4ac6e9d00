"""Cost of the learned feed-forward (docs/learned.md): a tuner step and Monte-Carlo throughput,
each with a 2 x 32 network against the same run without it, measured in one run.

    python -m benchmarks.learned [--smoke] [--batch 32] [--mc-n 4096]

Tuner step: the tuner's objective (`tuning.loss.batch_loss`, paper mode, reference
"spacecraft", coupled inversion, 10 s landings of the paper setting), `jit(value_and_grad)`
with respect to the gains alone, and with respect to the gains and the network's weights
(as `python -m tuning.tune --learned mlp` differentiates it). Monte-Carlo: `jaxemu.monte_carlo`
(feedback mode, default spreads and gusts) with and without the network. The network's last
layer is set nonzero (a trained one), so that it is not dropped as untrained. Compile runs are
discarded and reported apart; each time is the best of 5 calls (Monte-Carlo: of 3 runs) (block_until_ready); the ratios
are issue 19's targets: tuner step <= 3x, Monte-Carlo >= 0.3x.
"""
from __future__ import annotations

import argparse
import sys

import equinox as eqx
import jax
import jax.numpy as jnp

import jaxemu as je
from tuning.batches import default_ranges, random_batch
from tuning.loss import LossConfig, batch_loss

from .common import timed, write_results

OPTIONS = {"inversion": "coupled", "reference": "spacecraft"}


def trained_like(net, key=3):
    """`net` with its last layer drawn small and nonzero (a network that is not elided)."""
    last = net.layers[-1]
    w = 1e-3 * jax.random.normal(jax.random.PRNGKey(key), last.weight.shape, last.weight.dtype)
    return eqx.tree_at(lambda n: n.layers[-1].weight, net, w)


def tuner_step(B: int, ranges, width: int, depth: int) -> dict:
    batch = random_batch(jax.random.PRNGKey(0), B, ranges)
    p, g = je.paper_params(), je.default_gains("paper")
    n = je.n_steps_for(batch.tf, 0.01)
    net = trained_like(je.LearnedFeedforward.planar(p, key=1, width=width, depth=depth))

    def loss(gains, learned):
        numeric = None if learned is None else {"learned": learned}
        return batch_loss(gains, batch, p, LossConfig(), mode="paper", n_steps=n,
                          options=OPTIONS, numeric=numeric)[0]

    plain = jax.jit(jax.value_and_grad(lambda g: loss(g, None)))
    joint = jax.jit(jax.value_and_grad(loss, argnums=(0, 1)))
    c0, t0, _ = timed(plain, g, repeat=5)
    c1, t1, _ = timed(joint, g, net, repeat=5)
    return {"batch": B, "steps": n, "width": width, "depth": depth, "without_s": t0,
            "with_s": t1, "ratio": t1 / t0, "compile_without_s": c0 - t0,
            "compile_with_s": c1 - t1}


def mc_throughput(n: int, width: int, depth: int, dist) -> dict:
    p, g = je.paper_params(), je.default_gains("feedback")
    net = trained_like(je.LearnedFeedforward.planar(p, key=1, width=width, depth=depth))
    rates, compiles = {}, {}
    for name, learned in (("without", None), ("with", net)):
        best = 0.0
        for i in range(3):       # the first call's warm-up chunk is its compile, untimed
            r = je.monte_carlo(jax.random.PRNGKey(0), n, g, mode="feedback", dist=dist,
                               reference="spacecraft", learned=learned, warmup=True)
            best = max(best, r.info["trajectory_steps_per_second"])
            if i == 0:
                compiles[name] = r.info["compile_seconds"]
        rates[name] = best
    return {"n": n, "steps": r.info["steps"], "without": rates["without"],
            "with": rates["with"], "ratio": rates["with"] / rates["without"],
            "compile_without_s": compiles["without"], "compile_with_s": compiles["with"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.learned",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="tiny run for CI")
    ap.add_argument("--batch", type=int, default=32, help="tuner batch (landings)")
    ap.add_argument("--mc-n", type=int, default=4096, help="Monte-Carlo landings")
    ap.add_argument("--width", type=int, default=32)
    ap.add_argument("--depth", type=int, default=2)
    a = ap.parse_args(argv)
    for name in ("batch", "mc_n", "width"):
        if getattr(a, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(a, name)}")
    if a.depth < 0:
        ap.error(f"--depth must be >= 0, got {a.depth}")
    ranges = default_ranges("paper")
    dist = je.ScenarioDist()
    if a.smoke:
        ranges = je.Ranges(z0=(-1.0, -0.5), tf=(1.0, 1.0))
        dist = je.ScenarioDist(z0=(-1.0, -0.5), tf=(0.5, 0.5))
        a.batch, a.mc_n = 2, 8
    step = tuner_step(a.batch, ranges, a.width, a.depth)
    mc = mc_throughput(a.mc_n, a.width, a.depth, dist)
    print(f"network {a.depth} x {a.width}, float{'64' if jax.config.jax_enable_x64 else '32'}, "
          f"{jax.local_device_count()} {jax.devices()[0].platform} device(s)")
    print(f"tuner step (value_and_grad, batch {step['batch']}, {step['steps']} steps): "
          f"{step['without_s']:.4f} s without, {step['with_s']:.4f} s with: "
          f"{step['ratio']:.2f}x (target <= 3x); compile {step['compile_without_s']:.1f} s / "
          f"{step['compile_with_s']:.1f} s")
    print(f"Monte-Carlo ({mc['n']} landings, {mc['steps']} steps): {mc['without']:.4g} "
          f"trajectory-steps/s without, {mc['with']:.4g} with: {mc['ratio']:.2f}x "
          f"(target >= 0.3x); compile {mc['compile_without_s']:.1f} s / "
          f"{mc['compile_with_s']:.1f} s")
    print("wrote", write_results("learned", {"tuner_step": step, "monte_carlo": mc,
                                              "dtype": str(jnp.result_type(float))}, a.smoke))
    return 0


if __name__ == "__main__":
    sys.exit(main())
