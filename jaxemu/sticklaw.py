"""The emulator's stick law as a component (SPEC section 5): reference sticks, Eq. 15's
signal, the PID and the stick law of `emulator_step`, with the emulator's state.

    law = StickLaw(gains, model, desired, mode="feedback", inversion="coupled")
    state = law.init(x_s0, x_h0, params)
    state, out = law.step(state, StickLawInput(t, x_s, x_h, f1, f2, field), params)

Numbers (gains, the emulator's `model`, the desired trajectory) are leaves; mode, inversion,
reference, saturation and dt are static. `params` (the plants') gives the stick limits and
Eq. 15's acceleration (SPEC section 5: plants, controller and Eq. 15 use `params`).
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax.numpy as jnp

from .components import check_finite, component, static
from .emulator import EmulatorInput, EmulatorState, Gains, emulator_init, emulator_step
from .helicopter import HelicopterState
from .inversion import field_reference_sticks, reference_sticks
from .options import check_bool, check_dt, check_inversion, check_mode, check_reference
from .params import Params, validate_params
from .spacecraft import SpacecraftState, spacecraft_acceleration_z

__all__ = ["StickLaw", "StickLawInput"]


class StickLawInput(NamedTuple):
    """What the stick law reads at step k."""
    t: Any                    # t_k [s]
    x_s: SpacecraftState      # spacecraft state at t_k
    x_h: HelicopterState      # helicopter state at t_k as measured (sensor noise added)
    f1: Any                   # clipped thrusts at t_k [N]
    f2: Any
    field: Callable | None = None   # closed-loop field (reference="spacecraft")
    point: Any = None               # the LoopPoint it acts on (default: x_s)


@component
class StickLaw:
    """Stick law `mode` ("paper" | "literal" | "feedback") with `gains` (`Gains`), the
    emulator's `model` (a `Params`), the `desired` trajectory it inverts when
    `reference="desired"` (a `Trajectory`/`HeldTrajectory`; None for "spacecraft"), the
    `inversion`, stick `saturate` and the step `dt` [s]."""

    gains: Gains
    model: Params
    desired: Any = None
    mode: str = static("paper")
    inversion: str = static("linear")
    reference: str = static("desired")
    saturate: bool = static(True)
    dt: float = static(0.01)

    def check(self, name: str = "stick law") -> "StickLaw":
        """Eager validation (ValueError/TypeError naming the field)."""
        check_mode(self.mode), check_inversion(self.inversion), check_reference(self.reference)
        check_bool("saturate", self.saturate), check_dt(self.dt)
        if not isinstance(self.gains, Gains):
            raise TypeError(f"gains must be a jaxemu.Gains, got {type(self.gains).__name__}")
        check_finite(self.gains, "gains")
        validate_params(self.model, "model")
        if self.reference == "desired" and self.desired is None:
            raise ValueError('reference="desired" needs a desired trajectory to invert')
        return self

    def init(self, x_s0: SpacecraftState, x_h0: HelicopterState, params: Params) -> EmulatorState:
        return emulator_init(x_s0.h)

    def reference_sticks(self, inp: StickLawInput):
        """(delta_collref, delta_rollref) at t_k (SPEC section 5, or beyond SPEC along the
        spacecraft's simulated motion)."""
        if self.reference == "spacecraft":
            point = inp.x_s if inp.point is None else inp.point
            return field_reference_sticks(point, inp.t, inp.field, self.model, self.inversion)
        return reference_sticks(self.desired, inp.t, self.model, self.inversion)

    def step(self, state: EmulatorState, inp: StickLawInput, params: Params):
        coll_ref, roll_ref = self.reference_sticks(inp)
        d2z = spacecraft_acceleration_z(inp.x_s, inp.f1, inp.f2, params)       # Eq. 15
        e_in = EmulatorInput(coll_ref, roll_ref, inp.f1, inp.f2, d2z, inp.x_s.h, inp.x_s.phi,
                             inp.x_h.h, inp.x_h.phi)
        return emulator_step(state, e_in, self.gains, self.model, dt=self.dt, mode=self.mode,
                             saturate=self.saturate, plant=params)
