"""`simulate` in three dimensions (docs/model.md section 14): the checks, the `SpatialLoop` of
one scenario and the 3-D observers, registered as the simulator of 3-D scenarios, so that
`jaxemu.simulate(Trajectory3D, Gains3D, params)` needs no other name.

Options the 3-D model does not have yet are refused before anything compiles: adapt (the
planar estimators), trim="measured", planar `Gains`, a controller that returns two thrusts (called eagerly on
shapes only, `jax.eval_shape`), a law object that reads planar inputs or returns two sticks
(its step on shapes only). track="position" (docs/model.md section 14.3)
needs, as in the plane, reference="spacecraft", inversion="coupled" and a law that closes its
loop on the helicopter (mode="feedback").
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core.options import Options
from ..core.params import Params
from ..emulation.layer3d import EmulationLayer3D
from ..emulation.laws import law_closes_loop
from ..emulation.laws3d import LawInput3D, make_law_3d
from ..plants.disturbance import NoDisturbance
from ..plants.helicopter3d import Helicopter3D
from ..plants.pair3d import SpatialPair
from ..plants.spacecraft3d import Spacecraft3D
from ..scenarios import divert3d, landing3d  # noqa: F401  (register DivertLanding3D, Trajectory3D)
from .loop import rollout
from .loop3d import SpatialLoop
from .observers3d import observer_3d
from .scenario import register_simulator, scenario_type
from .simulation import (check_run_inputs, checked_learned, run_batched, run_steps,
                         simulate_options)

__all__ = ["simulate_3d", "landing_loop_3d", "check_3d"]

_PLANAR_ONLY = {"adapt": "none", "trim": "model"}


def landing_loop_3d(traj, law, params: Params, options: Options = Options(), *,
                    model: Params | None = None, controller=None, disturbance=None,
                    dh0=0.0, dphi0=0.0, learned=None) -> SpatialLoop:
    """The `SpatialLoop` of one 3-D scenario (traceable; no checks); `learned`: a checked 3-D
    `LearnedFeedforward` or None."""
    model = params if model is None else model
    parts = scenario_type(traj).parts(traj, params, options.dt)
    keep = options.reference == "desired" or learned is not None    # learned: a feature
    layer = EmulationLayer3D(law, model, parts.desired if keep else None,
                             track_weight=options.track_weight, lateral=options.lateral_gains,
                             learned=learned, inversion=options.inversion,
                             reference=options.reference, track=options.track,
                             saturate=options.saturate, dt=options.dt,
                             catch_up=options.catch_up)
    ctrl = parts.controller if controller is None else controller
    return SpatialLoop(ctrl, layer, parts.x_s0, parts.n_own, desired=parts.desired,
                       disturbance=NoDisturbance() if disturbance is None else disturbance,
                       dh0=dh0, dphi0=dphi0,
                       plants=SpatialPair(Spacecraft3D(options.dt), Helicopter3D(options.dt)),
                       dt=options.dt)


def _simulate_one(traj, law, params, model, controller, disturbance, key, options, learned,
                  *, n, observer, checkpoint):
    loop = landing_loop_3d(traj, law, params, options, model=model, controller=controller,
                           disturbance=disturbance, learned=learned)
    return rollout(loop, params, n, key=key, observer=observer, checkpoint=checkpoint)


_simulate_jit = jax.jit(_simulate_one, static_argnames=("n", "observer", "checkpoint"))


def check_3d(traj, law, params, options, controller=None):
    """Eager checks a 3-D run needs beyond the planar ones: options, the controller's and the
    law's outputs (shapes only)."""
    for k, default in _PLANAR_ONLY.items():
        if getattr(options, k) != default:
            raise ValueError(f"{k}={getattr(options, k)!r} is not available in 3-D yet (the 3-D "
                             f"model flies {k}={default!r}; docs/3d.md)")
    if options.track == "position" and not law_closes_loop(law):
        raise ValueError('track="position" closes its loop on the helicopter: it needs mode='
                         '"feedback" (or a law that closes its loop)')
    single = jax.tree_util.tree_map(lambda a: jnp.asarray(a).reshape(-1)[0], traj)
    loop = landing_loop_3d(single, law, params, options, controller=controller,
                           disturbance=None)
    state = loop.init(params)
    _, thrust = jax.eval_shape(loop.controller.step, state.controller, 0.0, loop.x_s0, params)
    if len(thrust) != 5:
        raise ValueError(f"a 3-D controller returns (F1, F2, F3, F4, N), got {len(thrust)} "
                         "values (a planar controller?)")
    _check_law_outputs(law, state, loop)


def _check_law_outputs(law, state, loop):
    """The law's step on a `LawInput3D` (shapes only): a law that reads a field the 3-D
    stick-law input lacks (a planar law) or returns other than four sticks is refused."""
    z = jnp.zeros((), jnp.result_type(float))
    obs = LawInput3D(z, loop.dt, loop.x_s0, state.helicopter, *([z] * 14))
    try:
        _, sticks = jax.eval_shape(law.step, state.emulator.law, obs)
    except AttributeError as e:
        raise ValueError(f"the stick law {type(law).__name__} does not read a 3-D stick-law "
                         f"input ({e}): a planar law? A 3-D scenario needs a 3-D law "
                         "(jaxemu.FeedbackLaw3D, ...; docs/model.md section 14)") from None
    if not isinstance(sticks, (tuple, list)) or len(sticks) != 4:
        n = len(sticks) if isinstance(sticks, (tuple, list)) else type(sticks).__name__
        raise ValueError(f"a 3-D stick law returns four sticks (coll, roll, pitch, yaw), got "
                         f"{n} (a planar law?)")


def simulate_3d(traj, gains, params: Params, *, dt, mode, saturate, inversion, controller,
                model, n_steps, checkpoint, reference, track, track_weight, lateral_gains,
                adapt, adapt_gains, disturbance, key, observer, catch_up=0, learned=None, trim="model"):
    """`jaxemu.simulate` on a 3-D scenario (its keywords; see its docstring): returns a
    `Rollout3D` (or `TrackingErrors3D` with `observer=SaveMetrics()`)."""
    options = simulate_options(traj, mode, dt=dt, saturate=saturate, inversion=inversion,
                               reference=reference, track=track, track_weight=track_weight,
                               lateral_gains=lateral_gains, adapt=adapt,
                               adapt_gains=adapt_gains, catch_up=catch_up, trim=trim)
    law = make_law_3d(mode, gains)
    controller, model, disturbance, key = check_run_inputs(params, controller, n_steps,
                                                           checkpoint, model, disturbance, key)
    observer = observer_3d(observer, options.dt)
    check_3d(traj, law, params, options, controller)
    learned = checked_learned(learned, elide=True, dims=3)
    n_steps = run_steps(traj, n_steps, options.dt)
    run = lambda tr, k: _simulate_jit(tr, law, params, model, controller, disturbance, k,
                                      options, learned, n=n_steps, observer=observer,
                                      checkpoint=checkpoint)
    return run_batched(run, traj, key)


register_simulator(3, simulate_3d)
