"""The emulator's stick law as a component (SPEC section 5): reference sticks, Eq. 15's
signal, the PID and the stick law of `emulator_step`, with the emulator's state.

    law = StickLaw(gains, model, desired, mode="feedback", inversion="coupled")
    state = law.init(x_s0, x_h0, params)
    state, out = law.step(state, StickLawInput(t, x_s, x_h, f1, f2, field), params)

Numbers (gains, the emulator's `model`, the desired trajectory, the position-tracking weight
and lateral gains) are leaves; mode, inversion, reference, track, saturation and dt are
static. `params` (the plants') gives the stick limits and Eq. 15's acceleration (SPEC
section 5: plants, controller and Eq. 15 use `params`).

track="position" (beyond SPEC, SPEC 11; feedback mode with reference="spacecraft"): the
reference sticks invert the helicopter's thrust vector along the spacecraft's motion
(`inversion.position_reference_sticks`) and the feedback closes on altitude and lateral
position: the lateral PID (`LateralGains`) on e_y = y_s - y_h gives a roll correction
(its acceleration / g_h), which the roll PID adds to the thrust-vector roll phi_t. With
track_weight w, phi_t = w phi_pos + (1 - w) phi_s and the lateral correction is scaled by w:
w = 0 is attitude tracking through the same path.
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax.numpy as jnp

from ..core.components import check_finite, component, static
from .adaptation import DEFAULT_ADAPT, AdaptGains, adapt_init, adapt_record, adapt_step
from .emulator import (EmulatorInput, EmulatorState, Gains, PIDState, pid_step, emulator_init,
                       emulator_step)
from ..plants.helicopter import HelicopterState
from .inversion import field_reference_sticks, position_reference_sticks, reference_sticks
from ..core.options import (DEFAULT_LATERAL, LateralGains, as_lateral_gains, check_bool, check_dt,
                      check_inversion, check_mode, check_options, check_reference, check_track,
                      check_track_weight)
from ..core.params import Params, validate_params
from ..plants.spacecraft import SpacecraftState, spacecraft_acceleration_z

__all__ = ["StickLaw", "StickLawInput", "StickLawState"]


class StickLawState(NamedTuple):
    emulator: EmulatorState     # double integral and the two PIDs of Eq. 11/12
    lateral: Any = ()           # the lateral PID (track="position")
    adapt: Any = ()             # observers / estimator (adapt != "none")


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
    track_weight: Any = 1.0
    lateral: LateralGains = DEFAULT_LATERAL
    adapt_gains: AdaptGains = DEFAULT_ADAPT
    mode: str = static("paper")
    inversion: str = static("linear")
    reference: str = static("desired")
    track: str = static("attitude")
    adapt: str = static("none")
    saturate: bool = static(True)
    dt: float = static(0.01)

    def check(self, name: str = "stick law") -> "StickLaw":
        """Eager validation (ValueError/TypeError naming the field)."""
        check_mode(self.mode), check_inversion(self.inversion), check_reference(self.reference)
        check_bool("saturate", self.saturate), check_dt(self.dt), check_track(self.track)
        check_track_weight(self.track_weight), as_lateral_gains(self.lateral)
        check_options({"inversion": self.inversion, "reference": self.reference,
                       "track": self.track})
        if self.track == "position" and self.mode != "feedback":
            raise ValueError('track="position" closes its loop on the helicopter: it needs '
                             'mode="feedback"')
        if not isinstance(self.gains, Gains):
            raise TypeError(f"gains must be a jaxemu.Gains, got {type(self.gains).__name__}")
        check_finite(self.gains, "gains")
        validate_params(self.model, "model")
        if self.reference == "desired" and self.desired is None:
            raise ValueError('reference="desired" needs a desired trajectory to invert')
        return self

    def init(self, x_s0: SpacecraftState, x_h0: HelicopterState, params: Params) -> StickLawState:
        emu = emulator_init(x_s0.h)
        ad = adapt_init(x_h0, self.model, self.adapt_gains) if self.adapt != "none" else ()
        return StickLawState(emu, emu.coll if self.track == "position" else (), ad)

    def reference_sticks(self, inp: StickLawInput, model: Params | None = None):
        """(delta_collref, delta_rollref) at t_k (SPEC section 5, or beyond SPEC along the
        spacecraft's simulated motion), inverting `model` (default: the law's own)."""
        model = self.model if model is None else model
        if self.reference == "spacecraft":
            point = inp.x_s if inp.point is None else inp.point
            return field_reference_sticks(point, inp.t, inp.field, model, self.inversion)
        return reference_sticks(self.desired, inp.t, model, self.inversion)

    def step(self, state: StickLawState, inp: StickLawInput, params: Params):
        d2z = spacecraft_acceleration_z(inp.x_s, inp.f1, inp.f2, params)       # Eq. 15
        lateral, target, ad, model = state.lateral, None, state.adapt, self.model
        corr = (0.0, 0.0)
        if self.adapt != "none":
            ad, corr, model = adapt_step(ad, self.adapt, self.adapt_gains, self.model,
                                         inp.x_h.h, inp.x_h.phi, self.dt)
        if self.track == "position":
            point = inp.x_s if inp.point is None else inp.point
            coll_ref, roll_ref, phi_t = position_reference_sticks(
                point, inp.t, inp.field, model, self.track_weight)
            g = self.lateral
            lat, lateral = pid_step(state.lateral, inp.x_s.y - inp.x_h.y, g.k_y, g.kd_y, g.ki_y,
                                self.dt)
            target = phi_t + self.track_weight * lat / model.g_h
        else:
            coll_ref, roll_ref = self.reference_sticks(inp, model)
        if self.adapt != "none":
            coll_ref, roll_ref = coll_ref + corr[0], roll_ref + corr[1]
        e_in = EmulatorInput(coll_ref, roll_ref, inp.f1, inp.f2, d2z,
                             inp.x_s.h, inp.x_s.phi, inp.x_h.h, inp.x_h.phi, target)
        emu, out = emulator_step(state.emulator, e_in, self.gains, model, dt=self.dt,
                                 mode=self.mode, saturate=self.saturate, plant=params)
        if self.adapt != "none":
            ad = adapt_record(ad, inp.x_h.h, inp.x_h.phi, out.coll, out.roll)
            out = out._replace(estimate_bound=ad.at_bound)
        return StickLawState(emu, lateral, ad), out
