"""`simulate`: fly the closed loop along a landing trajectory (docs/model.md sections 2-7).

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
from ..core.options import OPTIONS, Options, check_positive_int
from ..core.params import Params, validate_params
from ..control.controller import as_controller
from ..emulation.emulator import Gains
from ..emulation.laws import law_closes_loop, make_law
from ..emulation.layer import EmulationLayer
from ..plants.disturbance import NoDisturbance
from ..plants.helicopter import Helicopter
from ..plants.pair import PlanarPair
from ..plants.spacecraft import Spacecraft
from .loop import ClosedLoop, rollout
from .metrics import TrackingErrors, tracking_errors
from .observers import Rollout, SaveMetrics, check_observer
from .scenario import scenario_dims, scenario_type, simulator_for

__all__ = ["simulate", "streaming_errors", "tracking_errors", "n_steps_for", "landing_loop",
           "Rollout", "TrackingErrors", "StreamedErrors", "check_disturbance", "simulate_options",
           "run_steps", "run_batched", "checked_learned"]

#: The metrics-only result (the name of `streaming_errors`' result before the engine).
StreamedErrors = TrackingErrors


def n_steps_for(tf, dt: float) -> int:
    """n = round(tf / dt) for a concrete tf (the largest, for a batch)."""
    return int(np.round(np.max(np.asarray(tf, dtype=float)) / dt))


def landing_loop(traj, law, params: Params, options: Options = Options(), *,
                 model: Params | None = None, controller=None, disturbance=None, dh0=0.0,
                 dphi0=0.0, learned=None) -> ClosedLoop:
    """The `ClosedLoop` of one scenario (traceable; no checks): its type's parts (initial
    state, desired trajectory, default controller unless `controller` replaces it), the
    stick `law` (a law object, `make_law`) in the emulation layer with `options` and the
    `learned` feed-forward (a checked `LearnedFeedforward` or None), both plants at rest (the
    helicopter offset by dh0 [m], dphi0 [rad])."""
    model = params if model is None else model
    o, dt = options, options.dt
    parts = scenario_type(traj).parts(traj, params, dt)
    keep = o.reference == "desired" or learned is not None    # learned: a feature
    layer = EmulationLayer(law, model, parts.desired if keep else None,
                           track_weight=o.track_weight, lateral=o.lateral_gains,
                           adapt_gains=o.adapt_gains, learned=learned, inversion=o.inversion,
                           reference=o.reference, track=o.track, adapt=o.adapt,
                           catch_up=o.catch_up, trim=o.trim,
                           saturate=o.saturate, dt=dt)
    ctrl = parts.controller if controller is None else controller
    return ClosedLoop(ctrl, layer, parts.x_s0, parts.n_own, desired=parts.desired,
                      disturbance=NoDisturbance() if disturbance is None else disturbance,
                      dh0=dh0, dphi0=dphi0,
                      plants=PlanarPair(Spacecraft(dt), Helicopter(dt)), dt=dt)


def checked_learned(learned, elide: bool = False, dims: int = 2):
    """None, or the checked network of a `LearnedFeedforward` or its JSON dict for the layer of
    `dims` (`jaxemu.emulation.learned.layer_learned`, imported only then: equinox loads when a
    network is used); ValueError for a network of the other dimension's layer."""
    if learned is None:
        return None
    from ..emulation.learned import layer_learned
    return layer_learned(learned, dims, elide)


def _simulate_one(traj, law, params, model, controller, disturbance, key, options, learned,
                  *, n, observer, checkpoint):
    loop = landing_loop(traj, law, params, options, model=model, controller=controller,
                        disturbance=disturbance, learned=learned)
    return rollout(loop, params, n, key=key, observer=observer, checkpoint=checkpoint)


_simulate_jit = jax.jit(_simulate_one, static_argnames=("n", "observer", "checkpoint"))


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


def simulate_options(traj, mode="paper", **kw) -> Options:
    """The checked `Options` of a `simulate` call on `traj` (the scenario type's needs too)."""
    options = Options.make(**kw)
    need = getattr(scenario_type(traj), "required_reference", None)
    if need is not None and options.reference != need:
        raise ValueError(f'a {type(traj).__name__} needs reference="{need}" (it has no desired '
                         f'trajectory to invert)')
    return options


def run_steps(traj, n_steps, dt: float) -> int:
    """The number of steps of a call: `n_steps`, else round(tf/dt) of a concrete tf."""
    if n_steps is not None:
        return int(n_steps)
    if not is_concrete(traj.tf):
        raise ValueError("n_steps must be given when traj.tf is traced (inside jit/vmap): "
                         "pass n_steps=round(tf/dt)")
    n = n_steps_for(traj.tf, dt)
    if n < 1:
        raise ValueError(f"traj.tf must be at least dt/2 = {dt / 2} s, got {traj.tf!r}")
    return n


def simulate(traj: Trajectory, gains: Gains, params: Params, *, dt: float = OPTIONS["dt"],
             mode: str = "paper", saturate: bool = OPTIONS["saturate"],
             inversion: str = OPTIONS["inversion"], controller=None,
             model: Params | None = None, n_steps: int | None = None,
             checkpoint: int | None = None, reference: str = OPTIONS["reference"],
             track: str = OPTIONS["track"], track_weight=OPTIONS["track_weight"],
             lateral_gains=OPTIONS["lateral_gains"], adapt: str = OPTIONS["adapt"],
             adapt_gains=OPTIONS["adapt_gains"], disturbance=None, key=None,
             observer=None, learned=None, catch_up: int = OPTIONS["catch_up"],
             trim: str = OPTIONS["trim"]):
    """Fly the closed loop along `traj` (docs/model.md sections 2-7) and return the `Rollout`.

    Args:
      traj: desired trajectory (`landing_trajectory`), or a `DivertLanding` (docs/model.md section 11: the
        built-in guidance flies it, reference="spacecraft" required); a batched one is run
        under `vmap` and gives a batched result.
      gains: emulator `Gains` (`default_gains(mode)`); concrete non-finite gains raise.
      params: the plants' `Params`.
      dt: step [s]; the run has n = round(tf/dt) steps (docs/model.md section 6).
      mode: stick law, "paper" | "literal" | "feedback" (docs/model.md section 5).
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
      reference: what the reference sticks invert: "desired" (docs/model.md section 5) or "spacecraft"
        (beyond the model contract, off by default: the spacecraft's simulated state, exact derivatives by
        `jax.jvp` along the closed loop, the controller's state held over the step).
      track: "attitude" (h, phi: docs/model.md section 5) or "position" (h, y: beyond the model contract, docs/model.md section 11; feedback
        mode, reference="spacecraft", inversion="coupled"), with track_weight in [0, 1]
        (1: position, 0: attitude) and lateral_gains (`LateralGains` or its dict; None: the
        default) for the lateral PID.
      adapt: "none" | "disturbance" | "parameters" (beyond the model contract: `jaxemu.emulation.adaptation`), with
        adapt_gains (`AdaptGains` or a dict of some of its fields; None: the defaults).
      disturbance, key: beyond the model contract, e.g. `GustsAndNoise(...)` with a PRNG `key` (a batch
        uses `fold_in(key, i)` for trajectory i of the flattened batch).
      observer: `SaveRollout()` (default), `SaveMetrics()` (`TrackingErrors` only, memory
        independent of the horizon) or `SaveEvery(k)`.
      learned: a learned feed-forward on the reference sticks (docs/model.md section 15,
        docs/learned.md): a `jaxemu.LearnedFeedforward` or its JSON dict (a gains file's
        options["learned"]); None: none. An untrained one (last layer exactly zero, a
        concrete network) is dropped before compiling (`learned.elide_untrained`). A 3-D
        scenario takes a network built for the 3-D layer (`LearnedFeedforward.spatial`), a
        planar one the planar kind; the other is refused before compiling.
      catch_up: steps N of the collective catch-up (beyond the model contract, docs/model.md
        section 16.3, `jaxemu.emulation.catchup`): the first N collective references add the
        least-norm sticks that bring the actuator from its known start (theta_hover, at rest)
        onto the state the inversion assumes; 0 (default): none. Both tracks, planar and 3-D.
      trim: the emulator's collective trim (beyond the model contract, docs/model.md section
        16.3): "model" (default: its model's) or "measured" (the stick that held the
        helicopter's hover before the start, `jaxemu.plants.helicopter.trim_stick` of
        `params`); with adapt="none" an offset of the reference collective, with an
        adaptation the estimator's start. Planar only.
    Returns the observer's result; `status` and `first_failure` report a failed rollout.
    A 3-D scenario (`Trajectory3D`, docs/model.md section 14) takes `Gains3D` and returns a
    `Rollout3D` (`jaxemu.engine.simulation3d`).
    """
    dims = scenario_dims(traj)
    if dims != 2:
        return simulator_for(dims)(
            traj, gains, params, dt=dt, mode=mode, saturate=saturate, inversion=inversion,
            controller=controller, model=model, n_steps=n_steps, checkpoint=checkpoint,
            reference=reference, track=track, track_weight=track_weight,
            lateral_gains=lateral_gains, adapt=adapt, adapt_gains=adapt_gains,
            disturbance=disturbance, key=key, observer=observer, catch_up=catch_up,
            learned=learned, trim=trim)
    options = simulate_options(traj, mode, dt=dt, saturate=saturate, inversion=inversion,
                               reference=reference, track=track, track_weight=track_weight,
                               lateral_gains=lateral_gains, adapt=adapt,
                               adapt_gains=adapt_gains, catch_up=catch_up, trim=trim)
    law = make_law(mode, gains)
    if options.track == "position" and not law_closes_loop(law):
        raise ValueError('track="position" closes its loop on the helicopter: it needs mode='
                         '"feedback" (or a law that closes its loop)')
    controller, model, disturbance, key = check_run_inputs(params, controller, n_steps,
                                                           checkpoint, model, disturbance, key)
    observer = check_observer(observer, options.dt)
    learned = checked_learned(learned, elide=True)
    n_steps = run_steps(traj, n_steps, options.dt)
    run = lambda tr, k: _simulate_jit(tr, law, params, model, controller, disturbance, k,
                                      options, learned, n=n_steps, observer=observer,
                                      checkpoint=checkpoint)
    return run_batched(run, traj, key)


def check_run_inputs(params, controller, n_steps, checkpoint, model, disturbance, key):
    """The eager checks of a `simulate` call shared by every dimension: (controller, model,
    disturbance, key) checked (TypeError / ValueError naming the argument)."""
    validate_params(params, "params")
    controller = as_controller(controller)
    check_positive_int("n_steps", n_steps, allow_none=True)
    check_positive_int("checkpoint", checkpoint, allow_none=True)
    model = params if model is None else validate_params(model, "model")
    disturbance, key = check_disturbance(disturbance, key)
    return controller, model, disturbance, key


def run_batched(run, traj, key):
    """`run(traj, key)` on one scenario, or under `vmap` over a batched one (flattened, key
    `fold_in(key, i)` for scenario i), reshaped back to the batch's shape."""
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
