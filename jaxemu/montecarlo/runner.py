"""Vectorised Monte-Carlo of the emulation error, in chunks (memory does not grow with n) and
sharded over the local devices.

Scenario i is drawn from `jax.random.fold_in(key, i)` alone (`jaxemu.scenarios.landing`), so results
do not depend on the chunk size or on the number of devices. Each scenario is one call of the
rollout engine with the metrics-only observer: `params` is the nominal plant, each scenario
perturbs its own copy and the emulator keeps the nominal `model`, so model error shows up as
emulation error. `jaxemu.Gains3D` (or a `ScenarioDist3D`) runs 3-D landings (`runner3d`); the
chunked execution, the summary and the worst cases are shared (`chunks`).
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from ..control.controller import as_controller
from ..control.trajectory import landing_trajectory
from ..core.options import OPTIONS, Options
from ..core.params import Params, paper_params, validate_params
from ..emulation.emulator import Gains
from ..emulation.laws import make_law
from ..emulation.laws3d import Gains3D
from ..engine.loop import rollout
from ..engine.observers import SaveMetrics
from ..engine.scenario import scenario_type
from ..engine.simulation import checked_learned, landing_loop
from ..plants.disturbance import PlantDrift
from ..scenarios.divert import DivertRanges, sample_diverts
from ..scenarios.landing import (UNCERTAIN, DriftRanges, ScenarioDist, perturbed_params,
                                 sample_scenarios)
from ..scenarios.landing3d import ScenarioDist3D
from .chunks import (DIVERT_METRICS, DIVERT_STREAM, METRICS, METRICS_3D, MonteCarloResult,
                     check_divert, check_run, chunk_for, gusts_of, run_chunks,
                     summarise_metrics, worst)
from .runner3d import monte_carlo_3d

__all__ = ["METRICS", "METRICS_3D", "DIVERT_METRICS", "MonteCarloResult", "monte_carlo",
           "summarise_metrics", "worst", "run_scenarios", "gusts_of"]


#: The sub-stream of identified-spread draws (scenario i: fold_in(its key, SPREAD_STREAM)).
SPREAD_STREAM = 0x53505244


def _plant(sc, params, spread):
    """Scenario sc's plant: the uniform relative spreads, or a draw of the identified one."""
    if spread is None:
        return perturbed_params(params, sc.scale)
    return spread.draw(jax.random.fold_in(sc.key, SPREAD_STREAM), params)


#: The sub-stream of drift draws (scenario i: fold_in(its key, DRIFT_STREAM)).
DRIFT_STREAM = 0x44524654


def _drift(sc, drift, dtype):
    """Scenario sc's (c_atm_drift, thrust_sag) of `DriftRanges` drift."""
    u = jax.random.uniform(jax.random.fold_in(sc.key, DRIFT_STREAM), (2,), dtype)
    return jnp.stack([drift.c_atm * (2 * u[0] - 1), drift.sag * u[1]])


def _run_scenario(sc, landing, drift, law, params, model, controller, dist, options, spread,
                  learned, *, n):
    dt = options.dt
    traj = landing_trajectory(sc.z0, sc.phi0, sc.tf) if landing is None else landing
    plant = _plant(sc, params, spread)
    disturbance = gusts_of(dist, dt)
    if drift is not None:                  # drift: this scenario's (c_atm_drift, thrust_sag)
        disturbance = PlantDrift(disturbance, drift[0], drift[1], traj.tf, dt=dt)
    loop = landing_loop(traj, law, plant, options, model=model, controller=controller,
                        disturbance=disturbance, dh0=sc.dh0, dphi0=sc.dphi0, learned=learned)
    e = rollout(loop, plant, n, key=sc.key, observer=SaveMetrics(dt=dt))
    out = {k: getattr(e, k) for k in METRICS + ("diverged", "status", "first_failure")}
    rep = scenario_type(traj).landing(traj, e.final_spacecraft)
    if rep is not None:
        out.update(landing_miss_y=rep.miss_y, touchdown_speed=rep.speed,
                   landed=rep.landed)
    return out


def run_scenarios(key, index, law, params, dist, options, controller=None, divert=None,
                  spread=None, drift=None, learned=None, *, n):
    """Metrics and sampled inputs of scenarios `index` (traceable; one device's shard). With
    `divert` (`DivertRanges`), each scenario is a divert landing drawn from it (from
    fold_in(fold_in(key, DIVERT_STREAM), i)), with dist's spreads, offsets and gusts. With
    `drift` (`DriftRanges`) each scenario's helicopter drifts (`PlantDrift`). `learned`: a
    checked `LearnedFeedforward` in every scenario's emulation layer (None: none)."""
    sc = sample_scenarios(key, index, dist)
    if divert is None:
        landings = None
        inp = {"z0": sc.z0, "phi0": sc.phi0, "tf": sc.tf}
    else:
        landings = sample_diverts(jax.random.fold_in(key, DIVERT_STREAM), index, divert,
                                  params.g_s)
        inp = {k: getattr(landings, k) for k in ("z0", "tf", "y1", "t_div", "phi0")}
    dr = (None if drift is None else
          jax.vmap(lambda s: _drift(s, drift, jnp.result_type(float)))(sc))
    one = lambda s, ld, d: _run_scenario(s, ld, d, law, params, params, controller, dist,
                                         options, spread, learned, n=n)
    m = jax.vmap(one)(sc, landings, dr)
    inp.update({"dh0": sc.dh0, "dphi0": sc.dphi0})
    if drift is not None:
        inp.update({"c_atm_drift": dr[:, 0], "thrust_sag": dr[:, 1]})
    if spread is None:
        inp.update({u: getattr(params, u) * sc.scale[:, i] for i, u in enumerate(UNCERTAIN)})
    else:
        plants = jax.vmap(lambda s: _plant(s, params, spread))(sc)
        inp.update({u: getattr(plants, u) for u in spread.names})
    return m, inp


_run_chunk = jax.jit(run_scenarios, static_argnames=("n", "divert", "drift"))


def monte_carlo(key, n: int, gains: Gains, *, mode: str = "feedback",
                params: Params | None = None, dist: ScenarioDist | None = None,
                chunk: int | None = None, progress=None, first: int = 0, controller=None,
                warmup: bool = True, divert=None, spread=None, drift=None,
                dt: float = OPTIONS["dt"], saturate: bool = OPTIONS["saturate"],
                inversion: str = OPTIONS["inversion"],
                reference: str = OPTIONS["reference"], track: str = OPTIONS["track"],
                track_weight=OPTIONS["track_weight"],
                lateral_gains=OPTIONS["lateral_gains"], adapt: str = OPTIONS["adapt"],
                adapt_gains=OPTIONS["adapt_gains"], learned=None,
                catch_up: int = OPTIONS["catch_up"],
                trim: str = OPTIONS["trim"]) -> MonteCarloResult:
    """Run scenarios first .. first + n - 1 of `dist` with `gains`; per-scenario metrics and a
    summary.

    `dt`, `saturate`, `inversion`, `reference`, `track`, `track_weight`, `lateral_gains`,
    `adapt`, `adapt_gains`, `catch_up`, `trim` and `learned` (a `LearnedFeedforward` or its JSON dict) are
    `simulate`'s options (a gains file's "options" pass straight through); `divert`: a
    `DivertRanges` to draw divert landings from (docs/model.md section 11) instead of trajectories; `drift`: a
    `DriftRanges` of time-varying helicopters (`jaxemu.plants.disturbance.PlantDrift`); `controller` replaces Eq. 6 as in `simulate`. `chunk`
    scenarios run at once (default min(n, 8192)), split over all local devices along a `Mesh`
    axis; `progress(done, n)` is called after each chunk. `first` lets several processes
    (hosts) share one global stream: process i runs `first = i * n` and the union equals one
    run of all the scenarios. `warmup` runs one chunk first, untimed, so that the reported
    rate excludes compilation (a campaign of many calls turns it off after its first).

    3-D (docs/model.md section 14, docs/3d.md): `gains` a `jaxemu.Gains3D` flies 3-D landings
    (`jaxemu.landing_trajectory_3d`) drawn from `dist`, a `jaxemu.ScenarioDist3D` (None: its
    defaults); their metrics are METRICS_3D (`jaxemu.TrackingErrors3D`'s) and their inputs add
    pitch0 and the spread 3-D constants (`runner3d`); `learned` is then a network of the
    3-D layer, `divert` a `jaxemu.DivertRanges3D` (3-D divert landings). spread, drift,
    adapt and trim="measured" are planar only there (ValueError before compiling).
    """
    if isinstance(gains, Gains3D) or isinstance(dist, ScenarioDist3D):
        return monte_carlo_3d(
            key, n, gains, mode=mode, params=params, dist=dist, chunk=chunk, progress=progress,
            first=first, controller=controller, warmup=warmup, divert=divert, spread=spread,
            drift=drift, learned=learned, dt=dt, saturate=saturate, inversion=inversion,
            reference=reference, track=track, track_weight=track_weight,
            lateral_gains=lateral_gains, adapt=adapt, adapt_gains=adapt_gains,
            catch_up=catch_up, trim=trim)
    chunk = check_run(n, first, chunk)
    law = make_law(mode, gains)
    options = Options.make(dt=dt, saturate=saturate, inversion=inversion, reference=reference,
                           track=track, track_weight=track_weight, lateral_gains=lateral_gains,
                           adapt=adapt, adapt_gains=adapt_gains, catch_up=catch_up, trim=trim)
    controller = as_controller(controller)
    learned = checked_learned(learned)
    params = paper_params() if params is None else validate_params(params)
    dist = (ScenarioDist() if dist is None else dist).check()
    if divert is not None:
        check_divert(divert, DivertRanges, options.reference, float(params.g_s))
    _check_drift(drift)
    steps = int(round((dist.tf[1] if divert is None else divert.tf[1]) / dt))
    devices = jax.local_devices()
    nd = len(devices)
    chunk = chunk_for(n, chunk, nd)
    local = functools.partial(_run_chunk, law=law, params=params, dist=dist, options=options,
                              controller=controller, divert=divert, spread=spread,
                              drift=drift, learned=checked_learned(learned, elide=True),
                              n=steps)
    metrics, inputs, seconds, t_compile = run_chunks(local, key, n, first, chunk, devices,
                                                     warmup, progress)
    info = {"n": int(n), "first": int(first), "steps": steps, "devices": nd, "chunk": chunk,
            "seconds": seconds, "compile_seconds": t_compile,
            "trajectory_steps_per_second": n * steps / seconds,
            "mode": mode if isinstance(mode, str) else type(mode).__name__,
            "scenario": "landing" if divert is None else "divert",
            "drift": None if drift is None else drift.to_dict(),
            **{k: v for k, v in options.keywords().items()
               if k not in ("lateral_gains", "adapt_gains")}}
    if learned is not None:
        info["learned"] = learned.describe()
    return MonteCarloResult(metrics, inputs, summarise_metrics(metrics), info)


def _check_drift(drift):
    if drift is not None:
        if not isinstance(drift, DriftRanges):
            raise TypeError(f"drift must be a jaxemu.DriftRanges, got {type(drift).__name__}")
        drift.check()
