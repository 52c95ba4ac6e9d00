"""The scenario plug point (docs/engine.md): what a scenario type supplies to the engine.

A scenario type (a pytree class whose fields may be batched, e.g. `Trajectory`,
`DivertLanding`) is registered with an adapter, an object with

    required_reference: str | None       a reference the type needs (a divert: "spacecraft")
    parts(scenario, params, dt) -> ScenarioParts   initial states, desired trajectory, controller
    landing(scenario, x_s_final)          its landing check at tf (None: no landing criterion)

`simulate`, Monte-Carlo and the tuner look the adapter up by the scenario's type
(`scenario_type`); none of them branches on a scenario's class. Registering a new type adds a
module and edits none of the engine.
"""
from __future__ import annotations

from typing import Any, NamedTuple

__all__ = ["ScenarioParts", "register_scenario", "scenario_type", "SCENARIO_TYPES",
           "scenario_dims", "register_simulator", "simulator_for"]


class ScenarioParts(NamedTuple):
    """What one scenario gives the closed loop."""
    x_s0: Any            # the spacecraft's initial state
    desired: Any         # the desired trajectory (`HeldTrajectory`), or None
    controller: Any      # the spacecraft's default controller (a controller object)
    n_own: Any           # the scenario's own number of steps, round(tf / dt)


#: Registered scenario types and their adapters.
SCENARIO_TYPES: dict[type, Any] = {}


def register_scenario(cls: type, adapter) -> None:
    """Register `adapter` for scenarios of type `cls` (and its subclasses)."""
    for name in ("parts", "landing"):
        if not callable(getattr(adapter, name, None)):
            raise TypeError(f"a scenario adapter needs a method {name}(), got "
                            f"{type(adapter).__name__}")
    SCENARIO_TYPES[cls] = adapter


def scenario_type(scenario):
    """The adapter of `scenario`'s type, else TypeError naming the registered types."""
    for cls in type(scenario).__mro__:
        if cls in SCENARIO_TYPES:
            return SCENARIO_TYPES[cls]
    names = ", ".join(c.__name__ for c in SCENARIO_TYPES)
    raise TypeError(f"traj must be a registered scenario ({names}), got "
                    f"{type(scenario).__name__}")


def scenario_dims(scenario) -> int:
    """The dimension of a scenario's plants: its adapter's `dims` (2 when it has none)."""
    return int(getattr(scenario_type(scenario), "dims", 2))


#: `simulate` of other dimensions than the plane, by dimension (`register_simulator`).
SIMULATORS: dict[int, Any] = {}


def register_simulator(dims: int, fn) -> None:
    """`jaxemu.simulate` on a scenario of dimension `dims` calls `fn(traj, gains, params,
    **keywords)` (the 3-D engine registers itself so)."""
    SIMULATORS[int(dims)] = fn


def simulator_for(dims: int):
    if dims not in SIMULATORS:
        raise TypeError(f"no simulator registered for {dims}-D scenarios")
    return SIMULATORS[dims]
