"""Vectorised Monte-Carlo of the emulation error over initial conditions, model uncertainty,
gusts and sensor noise, in chunks (memory does not grow with n) and sharded over the local
devices.

Scenario i is drawn from `jax.random.fold_in(key, i)` alone, so results do not depend on the
chunk size or on the number of devices. Metrics are accumulated inside the scan (no
trajectory is kept). `params` is the nominal plant; each scenario perturbs its own copy and the
emulator keeps the nominal `model`, so model error shows up as emulation error.

    python -m jaxemu.montecarlo --n N --seed S [--mode M] [--gains FILE] [--chunk C]
                                [--json OUT] [--plot PNG] [--preset paper|mars]
"""
from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .emulator import Gains, check_inversion, check_mode, check_reference
from .params import Params, paper_params, validate_params
from .simulate import Disturbance, prepare_rollout
from .streaming import run_streaming
from .trajectory import landing_trajectory

__all__ = ["ScenarioDist", "mars_dist", "MonteCarloResult", "monte_carlo", "sample_scenarios",
           "perturbed_params", "validate_dist", "worst",
           "UNCERTAIN", "METRICS", "summarise_metrics"]

#: Plant constants perturbed by Monte-Carlo, as relative uniform spreads.
UNCERTAIN = ("c_atm", "m_h", "z_w", "k12", "k13", "act_a0")
METRICS = ("max_ez", "rms_ez", "max_ephi", "rms_ephi", "max_ey", "rms_ey", "max_guidance",
           "rms_guidance", "saturated_fraction", "min_thrust")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ScenarioDist:
    """The scenario distribution. Uniform draws unless stated.

    z0 [m], phi0 [rad], tf [s]: ranges of the trajectory; z0 is uniform on the feasible part of
      its range given tf (6 |z0| / tf^2 <= amax [m/s^2]).
    c_atm, m_h, z_w, k12, k13, act_a0 [-]: relative spreads: p = p_nominal (1 + s U(-1, 1)).
    dh0 [m], dphi0 [rad]: initial helicopter offset, uniform in [-x, x].
    gust_tau [s], gust_w, gust_v [m/s]: first-order Gauss-Markov gusts (vertical, lateral) with
      time constant tau and stationary standard deviations; they start from their stationary
      distribution. noise_h [m], noise_phi [rad]: standard deviations of white Gaussian sensor
      noise on the helicopter altitude and roll read by the `feedback` law.
    """
    z0: tuple = (-300.0, -30.0)
    phi0: tuple = (-math.pi / 5, math.pi / 5)
    tf: tuple = (8.0, 20.0)
    amax: float = 12.0
    c_atm: float = 0.03
    m_h: float = 0.10
    z_w: float = 0.20
    k12: float = 0.10
    k13: float = 0.10
    act_a0: float = 0.10
    dh0: float = 0.0
    dphi0: float = 0.0
    gust_tau: float = 2.0
    gust_w: float = 0.2
    gust_v: float = 0.2
    noise_h: float = 0.0
    noise_phi: float = 0.0

    def replace(self, **kw) -> "ScenarioDist":
        return validate_dist(dataclasses.replace(self, **kw))

    def to_dict(self) -> dict:
        return {f.name: (list(v) if isinstance(v, tuple) else float(v))
                for f in dataclasses.fields(self) for v in [getattr(self, f.name)]}


def mars_dist(**kw) -> ScenarioDist:
    """Mars descents: thrust >= 0 allows at most g_s of downward acceleration, so the cubic's
    peak 6 |z0| / tf^2 is kept below 0.9 g_s (3.34 m/s^2) with tf in [25, 40] s."""
    return ScenarioDist(tf=(25.0, 40.0), amax=0.9 * 3.711).replace(**kw)


def validate_dist(d: ScenarioDist) -> ScenarioDist:
    for name in ("z0", "phi0", "tf"):
        lo, hi = getattr(d, name)
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise ValueError(f"dist.{name} must be a finite range lo <= hi, got {(lo, hi)}")
    if d.tf[0] <= 0:
        raise ValueError(f"dist.tf must be > 0 s, got {d.tf}")
    if d.z0[1] >= 0:
        raise ValueError(f"dist.z0 must be below ground (negative), got {d.z0}")
    if not d.amax > 0:
        raise ValueError(f"dist.amax must be > 0 m/s^2, got {d.amax}")
    if -d.z0[1] * 6.0 / d.tf[1] ** 2 > d.amax:
        raise ValueError(f"dist: no feasible trajectory (6|z0|/tf^2 <= {d.amax}) in z0 {d.z0}, "
                         f"tf {d.tf}")
    for name in UNCERTAIN + ("dh0", "dphi0", "gust_w", "gust_v", "noise_h", "noise_phi"):
        v = getattr(d, name)
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"dist.{name} must be a finite spread >= 0, got {v!r}")
    for name in ("m_h", "c_atm", "act_a0", "k12"):
        if getattr(d, name) >= 1:
            raise ValueError(f"dist.{name} = {getattr(d, name)} would allow a non-positive "
                             f"{name}: relative spreads of positive constants must be < 1")
    if not (math.isfinite(d.gust_tau) and d.gust_tau > 0):
        raise ValueError(f"dist.gust_tau must be > 0 s, got {d.gust_tau!r}")
    return d


class Scenario(NamedTuple):
    z0: Any
    phi0: Any
    tf: Any
    scale: Any       # (len(UNCERTAIN),) multipliers of the uncertain constants
    dh0: Any
    dphi0: Any
    key: Any         # for gusts and sensor noise


def sample_scenarios(key, index, dist: ScenarioDist) -> Scenario:
    """Scenarios number `index` (an int array) of the stream `key`."""
    def one(i):
        k = jax.random.split(jax.random.fold_in(key, i), 5)
        dt = jnp.result_type(float)
        u = lambda kk, shape=(): jax.random.uniform(kk, shape, dt)
        tf = dist.tf[0] + (dist.tf[1] - dist.tf[0]) * u(k[0])
        z_lo = jnp.maximum(dist.z0[0], -dist.amax * tf**2 / 6.0)
        z0 = z_lo + (dist.z0[1] - z_lo) * u(k[1])
        phi0 = dist.phi0[0] + (dist.phi0[1] - dist.phi0[0]) * u(k[2])
        spreads = jnp.asarray([getattr(dist, n) for n in UNCERTAIN], dt)
        r = jax.random.uniform(k[3], (len(UNCERTAIN) + 2,), dt, -1.0, 1.0)
        scale = 1.0 + spreads * r[:len(UNCERTAIN)]
        return Scenario(z0, phi0, tf, scale, dist.dh0 * r[-2], dist.dphi0 * r[-1], k[4])
    return jax.vmap(one)(index)


def perturbed_params(params: Params, scale) -> Params:
    """`params` with each UNCERTAIN constant multiplied by `scale[i]` (traceable)."""
    return dataclasses.replace(params, **{n: getattr(params, n) * scale[i]
                                          for i, n in enumerate(UNCERTAIN)})


def _run_scenario(sc: Scenario, gains, params, model, dist, *, dt, n, mode, saturate,
                  inversion, reference):
    traj = landing_trajectory(sc.z0, sc.phi0, sc.tf)
    plant = perturbed_params(params, sc.scale)
    prep = prepare_rollout(traj, gains, plant, model, None, dt=dt, n=n, mode=mode,
                           saturate=saturate, inversion=inversion, reference=reference,
                           dh0=sc.dh0, dphi0=sc.dphi0)
    dtype = prep.t_all.dtype
    a = jnp.exp(-dt / dist.gust_tau)
    b = jnp.sqrt(1.0 - a**2)
    std = jnp.stack([dist.gust_w, dist.gust_v]).astype(dtype)
    kg = jax.random.split(sc.key, 2)

    def disturbance(gust, k):
        """Gauss-Markov gusts (stationary from the start) and white sensor noise."""
        xi = jax.random.normal(jax.random.fold_in(kg[1], k), (4,), dtype)
        d = Disturbance(gust[0], gust[1], dist.noise_h * xi[2], dist.noise_phi * xi[3])
        return a * gust + b * std * xi[:2], d

    g0 = jax.random.normal(kg[0], (2,), dtype) * std
    e = run_streaming(prep, n, disturbance=disturbance, dstate0=g0)
    return {k: getattr(e, k) for k in METRICS + ("diverged",)}


@functools.partial(jax.jit, static_argnames=("dt", "n", "mode", "saturate", "inversion",
                                             "reference"))
def _run_chunk(key, index, gains, params, dist, **kw):
    """Metrics and sampled inputs of scenarios `index` (one device's shard)."""
    sc = sample_scenarios(key, index, dist)
    m = jax.vmap(lambda s: _run_scenario(s, gains, params, params, dist, **kw))(sc)
    inp = {"z0": sc.z0, "phi0": sc.phi0, "tf": sc.tf, "dh0": sc.dh0, "dphi0": sc.dphi0,
           **{u: getattr(params, u) * sc.scale[:, i] for i, u in enumerate(UNCERTAIN)}}
    return m, inp


class MonteCarloResult(NamedTuple):
    metrics: dict        # METRICS + "diverged": (n,) NumPy arrays, scenario order
    inputs: dict         # z0, phi0, tf, dh0, dphi0 and each UNCERTAIN constant: (n,)
    summary: dict
    info: dict           # n, steps, devices, chunk, seconds, compile_seconds, throughput


def summarise_metrics(metrics: dict) -> dict:
    """{metric: {mean, std, p50, p90, p99, max}} over the runs that did not diverge, the counts
    of diverged runs and of runs with max|e_z| within 0.1 / 1 / 5 m."""
    ok = ~metrics["diverged"]
    out = {}
    for k in METRICS:
        v = np.asarray(metrics[k], float)[ok]
        out[k] = ({"mean": float(v.mean()), "std": float(v.std()),
                   **{f"p{q}": float(np.percentile(v, q)) for q in (50, 90, 99)},
                   "max": float(v.max())} if v.size else None)
    mez = np.where(ok, metrics["max_ez"], np.inf)
    out["count"] = {"n": int(len(ok)), "diverged": int((~ok).sum()),
                    **{f"within_{w}m": int((mez <= w).sum()) for w in (0.1, 1, 5)}}
    return out


def monte_carlo(key, n: int, gains: Gains, *, mode: str = "feedback",
                params: Params | None = None, dist: ScenarioDist | None = None,
                dt: float = 0.01, chunk: int | None = None, saturate: bool = True,
                inversion: str = "linear", reference: str = "desired",
                progress=None, first: int = 0) -> MonteCarloResult:
    """Run scenarios first .. first + n - 1 of `dist` with `gains`; per-scenario metrics and a
    summary.

    `chunk` scenarios run at once (default min(n, 8192)), split over all local devices along a
    `Mesh` axis; `progress(done, n)` is called after each chunk. `first` lets several
    processes (hosts) share one global stream: process i runs `first = i * n` and the union
    equals one run of all the scenarios.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if isinstance(first, bool) or not isinstance(first, (int, np.integer)) or first < 0:
        raise ValueError(f"first must be a non-negative integer, got {first!r}")
    if chunk is not None and (isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer))
                              or chunk <= 0):
        raise ValueError(f"chunk must be a positive integer, got {chunk!r}")
    if not isinstance(gains, Gains):
        raise TypeError(f"gains must be a jaxemu.Gains, got {type(gains).__name__}")
    check_mode(mode), check_inversion(inversion), check_reference(reference)
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number (s), got {dt!r}")
    params = paper_params() if params is None else validate_params(params)
    dist = validate_dist(ScenarioDist() if dist is None else dist)
    steps = int(round(dist.tf[1] / dt))
    devices = jax.local_devices()
    nd = len(devices)
    chunk = int(min(n, 8192) if chunk is None else chunk)
    # a multiple of the device count, at least 2 a device: a batch of one compiles to scalar
    # code whose results can differ from the vectorised code in the last bits
    chunk = max(-(-chunk // nd), 2) * nd
    sharding = NamedSharding(Mesh(np.array(devices), ("scenarios",)), PartitionSpec("scenarios"))
    kw = dict(dt=float(dt), n=steps, mode=mode, saturate=saturate, inversion=inversion,
              reference=reference)

    # The scenario axis of each chunk is a global array sharded over a Mesh of the local
    # devices (NamedSharding). Each device runs the same single-device program on its own
    # shard (dispatch is asynchronous, so the devices work in parallel) and the outputs are
    # assembled back into sharded global arrays. A scenario's arithmetic then does not depend
    # on the device count: compiling the whole chunk as one partitioned program (jit over
    # sharded inputs, or shard_map) was seen to change float32 results in the last bits.
    local = functools.partial(_run_chunk, **kw)
    shard = chunk // nd
    t0 = time.perf_counter()
    # compile once per device, outside the timed loop, through the same sharded path (a shard
    # of a NamedSharding array and a plain device_put array are different jit cache keys)
    warm = jax.device_put(jnp.zeros(chunk, dtype=jnp.int32), sharding)
    jax.block_until_ready([local(key, sh.data, gains, params, dist)
                           for sh in warm.addressable_shards])
    t_compile = time.perf_counter() - t0
    parts_m, parts_i = [], []
    t0 = time.perf_counter()
    for start in range(0, n, chunk):
        idx = jax.device_put(jnp.arange(first + start, first + start + chunk, dtype=jnp.int32),
                             sharding)
        outs = [local(key, sh.data, gains, params, dist) for sh in idx.addressable_shards]
        glue = lambda *leaves: jax.make_array_from_single_device_arrays(
            (chunk,), sharding, list(leaves))
        m, inp = jax.tree_util.tree_map(glue, *outs)
        take = min(chunk, n - start)
        parts_m.append({k: np.asarray(v)[:take] for k, v in m.items()})
        parts_i.append({k: np.asarray(v)[:take] for k, v in inp.items()})
        if progress is not None:
            progress(start + take, n)
    seconds = time.perf_counter() - t0
    metrics = {k: np.concatenate([p[k] for p in parts_m]) for k in parts_m[0]}
    inputs = {k: np.concatenate([p[k] for p in parts_i]) for k in parts_i[0]}
    info = {"n": int(n), "first": int(first), "steps": steps, "dt": float(dt), "devices": nd, "chunk": chunk,
            "seconds": seconds, "compile_seconds": t_compile,
            "trajectory_steps_per_second": n * steps / seconds, "mode": mode,
            "inversion": inversion, "reference": reference, "saturate": saturate}
    return MonteCarloResult(metrics, inputs, summarise_metrics(metrics), info)


def worst(result: MonteCarloResult, k: int = 10) -> list:
    """Sampled inputs and metrics of the k scenarios with the largest max|e_z| (diverged
    first)."""
    m = result.metrics
    order = np.argsort(-np.where(m["diverged"], np.inf, m["max_ez"]), kind="stable")[:k]
    return [{"index": int(i), **{n: float(v[i]) for n, v in result.inputs.items()},
             "max_ez": _num(m["max_ez"][i]), "diverged": bool(m["diverged"][i])} for i in order]


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


def main(argv=None) -> int:
    import argparse
    import json
    import os
    import sys

    ap = argparse.ArgumentParser(prog="python -m jaxemu.montecarlo",
                                 description="Monte-Carlo of the emulation error.")
    ap.add_argument("--n", type=int, required=True, help="number of scenarios")
    ap.add_argument("--seed", type=int, default=0, help="PRNG seed")
    ap.add_argument("--mode", choices=("paper", "literal", "feedback"), default=None,
                    help="stick law (default: the gains file's, else feedback)")
    ap.add_argument("--gains", help="gains file from python -m tuning.tune (its mode and "
                                    "options are used); default: default_gains(mode)")
    ap.add_argument("--chunk", type=int, help="scenarios per chunk (memory bound)")
    ap.add_argument("--json", dest="json_out", help="write the summary here")
    ap.add_argument("--plot", help="write histogram/CDF/error-vs-input PNG here")
    ap.add_argument("--preset", choices=("paper", "mars"), default="paper",
                    help="paper: Earth constants; mars: Mars gravity, bounded thrust, tf 25-40 s")
    ap.add_argument("--float64", action="store_true", help="run in double precision")
    a = ap.parse_args(argv)
    from .emulator import default_gains
    from .gainsfile import GainsFileError, load_gains_file
    from .params import mars_params
    if a.float64:
        jax.config.update("jax_enable_x64", True)
    try:
        if a.n <= 0:
            raise ValueError(f"--n must be a positive integer, got {a.n}")
        if a.chunk is not None and a.chunk <= 0:
            raise ValueError(f"--chunk must be a positive integer, got {a.chunk}")
        opts = {}
        if a.gains:
            gf = load_gains_file(a.gains)
            gains, mode, opts = gf["gains"], gf["mode"], dict(gf["options"])
            if a.mode and a.mode != mode:
                raise ValueError(f"--mode {a.mode} differs from the gains file's mode {mode}")
        else:
            mode = a.mode or "feedback"
            gains = default_gains(mode)
        params = mars_params() if a.preset == "mars" else paper_params()
        dist = mars_dist() if a.preset == "mars" else ScenarioDist()
    except (GainsFileError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    def bar(done, n):
        w = 30
        print(f"\r[{'#' * int(w * done / n)}{'.' * (w - int(w * done / n))}] {done}/{n} "
              f"scenarios", end="\n" if done == n else "", file=sys.stderr, flush=True)

    res = monte_carlo(jax.random.PRNGKey(a.seed), a.n, gains, mode=mode, params=params,
                      dist=dist, chunk=a.chunk, dt=opts.pop("dt", 0.01), progress=bar, **opts)
    s, info = res.summary, res.info
    print(f"{a.n} scenarios ({a.preset} preset, mode {mode}, options {opts or '{}'}), "
          f"{info['steps']} steps each, {info['devices']} device(s): {info['seconds']:.2f} s "
          f"(+{info['compile_seconds']:.1f} s compile), "
          f"{info['trajectory_steps_per_second']:.3g} trajectory-steps/s")
    print(f"{'metric':>20} {'mean':>10} {'std':>10} {'p50':>10} {'p90':>10} {'p99':>10} {'max':>10}")
    for k in METRICS:
        if s[k] is None:
            continue
        print(f"{k:>20} " + " ".join(f"{s[k][q]:>10.4g}" for q in ("mean", "std", "p50", "p90",
                                                                  "p99", "max")))
    c = s["count"]
    print(f"diverged {c['diverged']}; max|e_z| within 0.1 m: {c['within_0.1m']}, 1 m: "
          f"{c['within_1m']}, 5 m: {c['within_5m']} of {c['n']}")
    if a.json_out:
        out = {"summary": s, "worst": worst(res), "info": info, "preset": a.preset,
               "seed": a.seed, "gains": dict(zip(Gains._fields, map(float, gains))),
               "options": opts, "dist": dist.to_dict()}
        tmp = a.json_out + ".tmp"
        with open(tmp, "w") as f:
            json.dump(out, f, indent=1)
        os.replace(tmp, a.json_out)
        print("wrote", a.json_out)
    if a.plot:
        from .plots import plot_monte_carlo
        plot_monte_carlo(res.metrics, res.inputs, a.plot,
                         f"{a.n} landings, {a.preset} preset, mode {mode}: emulation error")
        print("wrote", a.plot)
    return 0


if __name__ == "__main__":
    import sys
    sys.exit(main())
