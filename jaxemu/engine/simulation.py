"""`simulate`: fly the closed loop along a landing trajectory (SPEC sections 2-7).

A thin call of the rollout engine (`jaxemu.engine.loop.rollout`): the arguments are checked
eagerly (ValueError/TypeError naming the argument, before anything compiles), the loop is
built from its components, and the observer decides what comes back: the full `Rollout` by
default, `TrackingErrors` with `observer=SaveMetrics()` (= `streaming_errors`), or every k-th
sample with `SaveEvery(k)`.
"""
from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..core.components import check_finite, is_concrete
from ..control.controller import TrajectoryController, as_controller
from ..plants.disturbance import NoDisturbance
from ..emulation.emulator import Gains
from .loop import ClosedLoop, rollout
from ..plants.helicopter import Helicopter
from .metrics import TrackingErrors, tracking_errors
from .observers import Rollout, SaveMetrics, check_observer
from ..scenarios.divert import DivertLanding
from ..control.guidance import DivertGuidance
from ..emulation.adaptation import as_adapt_gains
from ..core.options import (OPTIONS, as_lateral_gains, check_bool, check_dt, check_inversion,
                      check_mode, check_options, check_positive_int, check_reference)
from ..core.params import Params, validate_params
from ..plants.spacecraft import Spacecraft, spacecraft_at_rest, spacecraft_init
from ..emulation.layer import StickLaw
from ..control.trajectory import HeldTrajectory, Trajectory

__all__ = ["simulate", "streaming_errors", "tracking_errors", "n_steps_for", "landing_loop",
           "Rollout", "TrackingErrors", "StreamedErrors", "check_disturbance"]

#: The metrics-only result (the name of `streaming_errors`' result before the engine).
StreamedErrors = TrackingErrors


def n_steps_for(tf, dt: float) -> int:
    """n = round(tf / dt) for a concrete tf (the largest, for a batch)."""
    return int(np.round(np.max(np.asarray(tf, dtype=float)) / dt))


def landing_loop(traj, gains: Gains, params: Params, *, model: Params | None = None,
                 controller=None, disturbance=None, dt: float = OPTIONS["dt"],
                 mode: str = "paper", saturate: bool = OPTIONS["saturate"],
                 inversion: str = OPTIONS["inversion"], reference: str = OPTIONS["reference"],
                 track: str = OPTIONS["track"], track_weight=OPTIONS["track_weight"],
                 lateral_gains=OPTIONS["lateral_gains"], adapt: str = OPTIONS["adapt"],
                 adapt_gains=OPTIONS["adapt_gains"], dh0=0.0, dphi0=0.0) -> ClosedLoop:
    """The `ClosedLoop` of one landing (traceable; no checks). Along a `Trajectory`: Eq. 6 on
    the trajectory held after its own round(tf/dt) steps unless `controller` replaces it. A
    `DivertLanding` (SPEC 11): the `DivertGuidance` law unless `controller` replaces it, no
    desired trajectory, from rest at y = 0. Both plants start at rest (the helicopter offset
    by dh0 [m], dphi0 [rad]); the stick law is `mode` with the options."""
    model = params if model is None else model
    if isinstance(traj, DivertLanding):
        desired = None
        ctrl = DivertGuidance(traj, dt=dt) if controller is None else controller
        x_s0 = spacecraft_at_rest(-jnp.asarray(traj.z0), traj.phi0, params)
    else:
        desired = HeldTrajectory.for_steps(traj, dt)
        ctrl = TrajectoryController(desired) if controller is None else controller
        x_s0 = spacecraft_init(traj, params)
    law = StickLaw(gains, model, desired if reference == "desired" else None,
                   track_weight=track_weight, lateral=as_lateral_gains(lateral_gains),
                   adapt_gains=as_adapt_gains(adapt_gains), mode=mode, inversion=inversion,
                   reference=reference, track=track, adapt=adapt, saturate=saturate, dt=dt)
    return ClosedLoop(ctrl, law, x_s0, jnp.round(traj.tf / dt), desired=desired,
                      disturbance=NoDisturbance() if disturbance is None else disturbance,
                      dh0=dh0, dphi0=dphi0, spacecraft=Spacecraft(dt), helicopter=Helicopter(dt),
                      dt=dt)


def _simulate_one(traj, gains, params, model, controller, disturbance, key, numeric, *, dt, n,
                  mode, saturate, inversion, reference, track, adapt, observer, checkpoint):
    loop = landing_loop(traj, gains, params, model=model, controller=controller,
                        disturbance=disturbance, dt=dt, mode=mode, saturate=saturate,
                        inversion=inversion, reference=reference, track=track, adapt=adapt,
                        **numeric)
    return rollout(loop, params, n, key=key, observer=observer, checkpoint=checkpoint)


_STATIC = ("dt", "n", "mode", "saturate", "inversion", "reference", "track", "adapt",
           "observer", "checkpoint")
_simulate_jit = jax.jit(_simulate_one, static_argnames=_STATIC)


def check_disturbance(disturbance, key):
    """The disturbance component (default: none) and its key, checked eagerly."""
    if disturbance is None:
        return NoDisturbance(), key
    if not (callable(getattr(disturbance, "init", None))
            and callable(getattr(disturbance, "step", None))):
        raise TypeError(f"disturbance must be a component with init/step (NoDisturbance, "
                        f"GustsAndNoise), got {type(disturbance).__name__}")
    check_finite(disturbance, "disturbance")
    if getattr(disturbance, "needs_key", True) and key is None:
        raise ValueError(f"{type(disturbance).__name__} draws random numbers: pass key=")
    return disturbance, key


def simulate(traj: Trajectory, gains: Gains, params: Params, *, dt: float = OPTIONS["dt"],
             mode: str = "paper", saturate: bool = OPTIONS["saturate"],
             inversion: str = OPTIONS["inversion"], controller=None,
             model: Params | None = None, n_steps: int | None = None,
             checkpoint: int | None = None, reference: str = OPTIONS["reference"],
             track: str = OPTIONS["track"], track_weight=OPTIONS["track_weight"],
             lateral_gains=OPTIONS["lateral_gains"], adapt: str = OPTIONS["adapt"],
             adapt_gains=OPTIONS["adapt_gains"], disturbance=None, key=None,
             observer=None):
    """Fly the closed loop along `traj` (SPEC sections 2-7) and return the `Rollout`.

    Args:
      traj: desired trajectory (`landing_trajectory`), or a `DivertLanding` (SPEC 11: the
        built-in guidance flies it, reference="spacecraft" required); a batched one is run
        under `vmap` and gives a batched result.
      gains: emulator `Gains` (`default_gains(mode)`); concrete non-finite gains raise.
      params: the plants' `Params`.
      dt: step [s]; the run has n = round(tf/dt) steps (SPEC section 6).
      mode: stick law, "paper" | "literal" | "feedback" (SPEC section 5).
      saturate: clip the sticks to their limits.
      inversion: reference-stick inversion, "linear" (the paper's) | "coupled".
      controller: replaces Eq. 6 (a landing algorithm under test): a function
        `(t, x_s, params) -> (F1, F2)` or a pytree object with `init`/`step` and its own state
        (`jaxemu.control.controller`); its thrusts are clipped to [f_min, f_max] like Eq. 6's.
      model: the emulator's own constants (default: `params`).
      n_steps: number of steps; needed when `traj.tf` is traced (under jit / vmap). In a
        batch of different tf, samples past a trajectory's own round(tf/dt) steps are marked
        not `valid` (its desired trajectory is held at its end there).
      checkpoint: if set, rematerialise the scan in segments of this many steps
        (`jax.checkpoint`): memory of a gradient grows with n/checkpoint, not n.
      reference: what the reference sticks invert: "desired" (SPEC section 5) or "spacecraft"
        (beyond SPEC, off by default: the spacecraft's simulated state, exact derivatives by
        `jax.jvp` along the closed loop, the controller's state held over the step).
      track: "attitude" (h, phi: SPEC 5) or "position" (h, y: beyond SPEC, SPEC 11; feedback
        mode, reference="spacecraft", inversion="coupled"), with track_weight in [0, 1]
        (1: position, 0: attitude) and lateral_gains (`LateralGains` or its dict; None: the
        default) for the lateral PID.
      adapt: "none" | "disturbance" | "parameters" (beyond SPEC: `jaxemu.emulation.adaptation`), with
        adapt_gains (`AdaptGains` or a dict of some of its fields; None: the defaults).
      disturbance, key: beyond SPEC, e.g. `GustsAndNoise(...)` with a PRNG `key` (a batch
        uses `fold_in(key, i)` for trajectory i of the flattened batch).
      observer: `SaveRollout()` (default), `SaveMetrics()` (`TrackingErrors` only, memory
        independent of the horizon) or `SaveEvery(k)`.
    Returns the observer's result; `status` and `first_failure` report a failed rollout.
    """
    check_mode(mode), check_inversion(inversion), check_reference(reference)
    dt = check_dt(dt)
    check_bool("saturate", saturate)
    check_options(dict(inversion=inversion, reference=reference, track=track,
                       track_weight=track_weight, adapt=adapt))
    lateral_gains = as_lateral_gains(lateral_gains)
    adapt_gains = as_adapt_gains(adapt_gains)
    if track == "position" and mode != "feedback":
        raise ValueError('track="position" closes its loop on the helicopter: it needs '
                         'mode="feedback"')
    controller = as_controller(controller)
    check_positive_int("n_steps", n_steps, allow_none=True)
    check_positive_int("checkpoint", checkpoint, allow_none=True)
    if not isinstance(traj, (Trajectory, DivertLanding)):
        raise TypeError(f"traj must be a jaxemu.Trajectory or DivertLanding, got "
                        f"{type(traj).__name__}")
    if isinstance(traj, DivertLanding) and reference != "spacecraft":
        raise ValueError('a DivertLanding has no desired trajectory to invert: it needs '
                         'reference="spacecraft"')
    if not isinstance(gains, Gains):
        raise TypeError(f"gains must be a jaxemu.Gains, got {type(gains).__name__}")
    check_finite(gains, "gains")
    validate_params(params, "params")
    model = params if model is None else validate_params(model, "model")
    disturbance, key = check_disturbance(disturbance, key)
    observer = check_observer(observer, dt)
    if n_steps is None:
        if not is_concrete(traj.tf):
            raise ValueError("n_steps must be given when traj.tf is traced (inside jit/vmap): "
                             "pass n_steps=round(tf/dt)")
        n_steps = n_steps_for(traj.tf, dt)
        if n_steps < 1:
            raise ValueError(f"traj.tf must be at least dt/2 = {dt / 2} s, got {traj.tf!r}")
    kw = dict(dt=dt, n=int(n_steps), mode=mode, saturate=bool(saturate), inversion=inversion,
              reference=reference, track=track, adapt=adapt, observer=observer,
              checkpoint=checkpoint)
    numeric = {"track_weight": track_weight, "lateral_gains": lateral_gains,
               "adapt_gains": adapt_gains}
    run = lambda tr, k: _simulate_jit(tr, gains, params, model, controller, disturbance, k,
                                      numeric, **kw)
    shape = traj.shape
    if shape == ():
        return run(traj, key)
    flat = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, shape).reshape(-1), traj)
    count = int(np.prod(shape))
    keys = None if key is None else jax.vmap(lambda i: jax.random.fold_in(key, i))(
        jnp.arange(count))
    out = jax.vmap(run)(flat, keys)
    return jax.tree_util.tree_map(lambda a: a.reshape(shape + a.shape[1:]), out)


def streaming_errors(traj: Trajectory, gains: Gains, params: Params, **kw) -> TrackingErrors:
    """`simulate(..., observer=SaveMetrics())`: `tracking_errors` without keeping the
    trajectory; same arguments as `simulate`, differentiable, vmap-able; with `checkpoint` the
    memory of a gradient is one carry per segment plus one segment's residuals."""
    if kw.get("observer") is not None:
        raise TypeError("streaming_errors takes no observer (it is SaveMetrics())")
    return simulate(traj, gains, params, observer=SaveMetrics(), **kw)
