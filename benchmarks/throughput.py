"""Throughput of a forward rollout reduced to tracking errors: trajectory-steps per second.

    python -m benchmarks.throughput [--smoke] [--batches 1 64 ...] [--no-float64]

jaxemu's user path `jit(vmap(simulate))` + `tracking_errors`, jaxemu.monte_carlo, the batched
NumPy peer and the SciPy solve_ivp peer (benchmarks.peers), float32 and float64, paper mode,
pure-inversion gains, 10 s trajectories (1000 steps). Compile time is reported separately
(first call) and excluded from the rates (best of 3 calls, block_until_ready).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxemu as je

from .common import timed, write_results
from .peers import simulate_numpy, simulate_scipy

BATCHES = (1, 64, 1024, 4096, 16384, 65536)


Z_RANGE = [(-200.0, -50.0)]     # smoke mode: tiny descents that stay feasible in 0.5 s


def _trajs(B, tf, seed=0):
    r = np.random.default_rng(seed)
    return r.uniform(*Z_RANGE[0], B), r.uniform(-0.6, 0.6, B), tf


def jax_rate(B, tf, dt=0.01):
    z0, phi0, _ = _trajs(B, tf)
    p, g = je.paper_params(), je.default_gains("paper")
    n = int(round(tf / dt))

    @jax.jit
    def run(z0, phi0):
        tr = je.landing_trajectory(z0, phi0, jnp.full_like(z0, tf))
        r = jax.vmap(lambda t: je.simulate(t, g, p, n_steps=n))(tr)
        e = je.tracking_errors(r)
        return e.max_ez, e.rms_ez
    dt_ = jnp.result_type(float)
    z0, phi0 = jnp.asarray(z0, dt_), jnp.asarray(phi0, dt_)
    nd = jax.local_device_count()
    if nd > 1 and B % nd == 0:
        # split the batch over the host devices (XLA_FLAGS=--xla_force_host_platform_device_count)
        from jax.sharding import Mesh, NamedSharding, PartitionSpec
        sh = NamedSharding(Mesh(np.array(jax.local_devices()), ("batch",)), PartitionSpec("batch"))
        z0, phi0 = jax.device_put(z0, sh), jax.device_put(phi0, sh)
    first, best, _ = timed(run, z0, phi0)
    return B * n / best, first


def mc_rate(B, tf):
    d = je.ScenarioDist(z0=Z_RANGE[0], phi0=(-0.6, 0.6), tf=(tf, tf), gust_w=0.0,
                        gust_v=0.0)
    g = je.default_gains("paper")
    je.monte_carlo(jax.random.PRNGKey(0), B, g, mode="paper", dist=d)           # compile
    r = je.monte_carlo(jax.random.PRNGKey(0), B, g, mode="paper", dist=d)
    return r.info["trajectory_steps_per_second"]


def numpy_rate(B, tf, dtype):
    z0, phi0, _ = _trajs(B, tf)
    t0 = time.perf_counter()
    simulate_numpy(z0, phi0, tf, je.default_gains("paper"), je.paper_params(), dtype=dtype)
    return B * round(tf / 0.01) / (time.perf_counter() - t0)


def scipy_rate(ntraj, tf):
    z0, phi0, _ = _trajs(ntraj, tf)
    t0 = time.perf_counter()
    for i in range(ntraj):
        simulate_scipy(z0[i], phi0[i], tf, je.default_gains("paper"), je.paper_params())
    return ntraj * round(tf / 0.01) / (time.perf_counter() - t0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.throughput",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="tiny run for CI")
    ap.add_argument("--batches", type=int, nargs="+", default=list(BATCHES))
    ap.add_argument("--no-float64", action="store_true")
    ap.add_argument("--numpy-max", type=int, default=65536,
                    help="largest batch for the NumPy peer")
    a = ap.parse_args(argv)
    tf, numpy_tf = (0.5, 0.5) if a.smoke else (10.0, 10.0)
    if a.smoke:
        Z_RANGE[0] = (-1.0, -0.5)
    batches = [8] if a.smoke else a.batches
    rows = []
    scipy_r = scipy_rate(1 if a.smoke else 2, tf)
    for x64 in ((False,) if a.no_float64 or a.smoke else (False, True)):
        with jax.enable_x64(x64):
            dtype = "float64" if x64 else "float32"
            for B in batches:
                jr, compile_s = jax_rate(B, tf)
                nr = numpy_rate(B, numpy_tf if B <= 4096 else 2.0,
                                np.float64 if x64 else np.float32) if B <= a.numpy_max else None
                mr = mc_rate(B, tf) if B >= 64 or a.smoke else None
                rows.append({"dtype": dtype, "batch": B, "jaxemu": jr, "compile_s": compile_s,
                             "monte_carlo": mr, "numpy": nr, "scipy": scipy_r,
                             "vs_numpy": jr / nr if nr else None, "vs_scipy": jr / scipy_r})
    print(f"{'dtype':>8} {'batch':>6} {'jaxemu':>10} {'mc path':>10} {'numpy':>10} "
          f"{'scipy':>9} {'x numpy':>8} {'x scipy':>9} {'compile s':>9}   (trajectory-steps/s)")
    for r in rows:
        f = lambda v, w=10: f"{v:>{w}.3g}" if v is not None else " " * (w - 1) + "-"
        print(f"{r['dtype']:>8} {r['batch']:>6} {f(r['jaxemu'])} {f(r['monte_carlo'])} "
              f"{f(r['numpy'])} {f(r['scipy'], 9)} {f(r['vs_numpy'], 8)} {f(r['vs_scipy'], 9)} "
              f"{r['compile_s']:>9.2f}")
    nd = jax.local_device_count()
    print(f"jaxemu on {nd} device(s) ({jax.devices()[0].platform})")
    name = "throughput" + ("" if nd == 1 else f"_{nd}dev")
    if "fast_math=true" in os.environ.get("XLA_FLAGS", ""):
        name += "_fastmath"
        print("XLA_FLAGS:", os.environ["XLA_FLAGS"])
    print("wrote", write_results(name, {"rows": rows, "steps": round(tf / 0.01),
                                        "smoke": a.smoke, "devices": nd}, a.smoke))
    return 0


if __name__ == "__main__":
    sys.exit(main())
