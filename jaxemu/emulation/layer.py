"""The emulation layer as a component (docs/model.md sections 5 and 9): reference sticks,
Eq. 10's emulator signals, Eq. 15's acceleration, then the stick law (`jaxemu.emulation.laws`:
a built-in one or a user's) and the stick limits, with the emulator's state.

    layer = EmulationLayer(make_law("feedback", gains), model, desired, inversion="coupled")
    state = layer.init(x_s0, x_h0, params)
    state, out = layer.step(state, LayerInput(t, x_s, x_h, f1, f2, field), params)

Numbers (the law's, the emulator's `model`, the desired trajectory, the position-tracking
weight, the lateral and adaptation gains) are leaves; inversion, reference, track, adapt,
saturation and dt are static. `params` (the plants') gives the stick limits and Eq. 15's
acceleration (section 5: plants, controller and Eq. 15 use `params`).

track="position" (beyond the paper, section 11; a law that closes its loop on the helicopter,
reference="spacecraft"): the reference sticks invert the helicopter's thrust vector along the
spacecraft's motion (`inversion.position_reference_sticks`) and the law's roll target is the
thrust-vector roll phi_t plus the lateral PID's correction (`LateralGains` on e_y = y_s - y_h,
its acceleration / g_h). With track_weight w, phi_t = w phi_pos + (1 - w) phi_s and the lateral
correction is scaled by w: w = 0 is attitude tracking through the same path.

learned (beyond the paper, section 15; `jaxemu.emulation.learned`): a `LearnedFeedforward`
adds out_scale * mlp(features / in_scale) to the reference sticks after the inversion and
before the adaptation's correction and the law's D/D1 terms; its features
(`planar_features`) are the spacecraft side's only, with the reference sticks of the nominal
`model` (before adaptation). None (the default) leaves the step as it was.

catch_up (beyond the paper, docs/model.md section 16.3; `jaxemu.emulation.catchup`): N > 0 adds,
over steps 0 .. N-1 (up to 2N-1 when it must stay inside the stick
limits), the stick sequence that brings the collective actuator from its known
start (theta_hover, at rest) onto the state the inversion assumes (either track: the attitude
or the position inversion's theta_ref); it is added last, after the learned and the
adaptation's corrections. 0 (the default) leaves the
step as it was.

trim="measured" (beyond the paper, docs/model.md section 16.3): the emulator reads the collective
stick that held the helicopter's level hover before the start (`jaxemu.plants.helicopter.trim_stick` of the
plants' `params`: the one number of the plant it is given) instead of assuming its model's.
With adapt="none" the reference collective is offset by the difference (with the adaptation's
corrections); "disturbance" and "parameters" start their estimators from that hover
(`adaptation.adapt_init`). "model" (the default) is the model contract's.
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

from ..core.components import component, static
from ..core.options import (DEFAULT_ADAPT, DEFAULT_LATERAL, AdaptGains, LateralGains,
                            as_lateral_gains, check_bool, check_dt, check_inversion,
                            check_options, check_reference, check_track, check_track_weight)
from ..core.params import Params, validate_params
from ..plants.helicopter import HelicopterState
from ..plants.spacecraft import SpacecraftState, spacecraft_acceleration_z
from ..plants.helicopter import trim_stick
from .adaptation import adapt_init, adapt_record, adapt_step, trim_offset
from .catchup import catch_up_init, catch_up_step
from .emulator import EmulatorState, advance_integral, emulator_init, pid_init, pid_step
from .inversion import (actuator_inverse, desired_theta, field_theta, position_reference_sticks,
                        position_theta)
from .laws import LawInput, check_law, clip_sticks, law_closes_loop, law_scalings

__all__ = ["EmulationLayer", "LayerInput", "LayerState"]


class LayerState(NamedTuple):
    emulator: EmulatorState     # Eq. 10's double integral
    law: Any                    # the stick law's state
    lateral: Any = ()           # the lateral PID (track="position")
    adapt: Any = ()             # observers / estimator (adapt != "none")
    catch: Any = ()             # the collective catch-up (catch_up > 0)
    trim: Any = ()              # trim="measured", adapt="none": the trim offset [rad]


class LayerInput(NamedTuple):
    """What the emulation layer reads at step k."""
    t: Any                    # t_k [s]
    x_s: SpacecraftState      # spacecraft state at t_k
    x_h: HelicopterState      # helicopter state at t_k as measured (sensor noise added)
    f1: Any                   # clipped thrusts at t_k [N]
    f2: Any
    field: Callable | None = None   # closed-loop field (reference="spacecraft")
    point: Any = None               # the LoopPoint it acts on (default: x_s)


@component
class EmulationLayer:
    """The stick `law` (a law object, `laws.make_law`), the emulator's `model` (a `Params`),
    the `desired` trajectory it inverts when `reference="desired"` (a `Trajectory` /
    `HeldTrajectory`; None for "spacecraft"; with `learned`, the scenario's desired trajectory
    if it has one: a feature), the `inversion`, stick `saturate`, the step `dt` [s], and the
    `learned` feed-forward (a `LearnedFeedforward`, None: none), and the collective
    `catch_up` [steps] (0: none)."""

    law: Any
    model: Params
    desired: Any = None
    track_weight: Any = 1.0
    lateral: LateralGains = DEFAULT_LATERAL
    adapt_gains: AdaptGains = DEFAULT_ADAPT
    learned: Any = None
    inversion: str = static("linear")
    reference: str = static("desired")
    track: str = static("attitude")
    adapt: str = static("none")
    saturate: bool = static(True)
    dt: float = static(0.01)
    catch_up: int = static(0)
    trim: str = static("model")

    def check(self) -> "EmulationLayer":
        """Eager validation (ValueError/TypeError naming the field)."""
        check_inversion(self.inversion), check_reference(self.reference)
        check_bool("saturate", self.saturate), check_dt(self.dt), check_track(self.track)
        check_track_weight(self.track_weight), as_lateral_gains(self.lateral)
        check_options({"inversion": self.inversion, "reference": self.reference,
                       "track": self.track, "catch_up": self.catch_up, "trim": self.trim})
        check_law(self.law)
        if self.track == "position" and not law_closes_loop(self.law):
            raise ValueError('track="position" closes its loop on the helicopter: it needs '
                             'mode="feedback" (or a law that closes its loop)')
        validate_params(self.model, "model")
        if self.reference == "desired" and self.desired is None:
            raise ValueError('reference="desired" needs a desired trajectory to invert')
        if self.learned is not None:            # equinox only when a network is used
            from .learned import PLANAR_LEARNED, check_learned
            check_learned(self.learned, **PLANAR_LEARNED)
        return self

    def init(self, x_s0: SpacecraftState, x_h0: HelicopterState, params: Params) -> LayerState:
        trim = trim_stick(params) if self.trim == "measured" else None   # read, not modelled
        ad = adapt_init(x_h0, self.model, self.adapt_gains, self.adapt, trim, self.dt) \
            if self.adapt != "none" else ()
        offset = trim_offset(trim, self.model) if trim is not None and self.adapt == "none" \
            else ()
        lateral = pid_init(x_s0.h) if self.track == "position" else ()
        catch = catch_up_init(self.catch_up, x_s0.h.dtype, self.saturate) if self.catch_up else ()
        return LayerState(emulator_init(x_s0.h), self.law.init(params, self.model), lateral, ad,
                          catch, offset)

    def reference_theta(self, inp: LayerInput, model: Params):
        """(theta_ref, theta_ref', theta_ref'', delta_rollref) of `reference_sticks`."""
        if self.reference == "spacecraft":
            point = inp.x_s if inp.point is None else inp.point
            return field_theta(point, inp.t, inp.field, model, self.inversion)
        return desired_theta(self.desired, inp.t, model, self.inversion)

    def reference_sticks(self, inp: LayerInput, model: Params | None = None):
        """(delta_collref, delta_rollref) at t_k (section 5, or beyond the paper along the
        spacecraft's simulated motion), inverting `model` (default: the law's own)."""
        model = self.model if model is None else model
        th, dth, d2th, roll_ref = self.reference_theta(inp, model)
        return actuator_inverse(th, dth, d2th, model), roll_ref

    def learned_sticks(self, state: LayerState, inp: LayerInput, coll_ref, roll_ref,
                       model: Params):
        """The reference sticks plus the learned correction (section 15). Its features take
        the reference sticks of the nominal model: those given, unless an adaptation has
        replaced the model (then inverted again with `self.model`)."""
        from .learned import planar_features
        nominal = (coll_ref, roll_ref)
        if model is not self.model:
            if self.track == "position":
                point = inp.x_s if inp.point is None else inp.point
                nominal = position_reference_sticks(point, inp.t, inp.field, self.model,
                                                    self.track_weight)[:2]
            else:
                nominal = self.reference_sticks(inp)
        feats = planar_features(inp.t, inp.x_s, inp.f1, inp.f2, *nominal, state.emulator,
                                self.desired)
        corr = self.learned(feats)
        return coll_ref + corr[..., 0], roll_ref + corr[..., 1]

    def step(self, state: LayerState, inp: LayerInput, params: Params):
        d2z = spacecraft_acceleration_z(inp.x_s, inp.f1, inp.f2, params)       # Eq. 15
        lateral, target, ad, model = state.lateral, None, state.adapt, self.model
        corr = (0.0, 0.0)
        if self.adapt != "none":
            ad, corr, model = adapt_step(ad, self.adapt, self.adapt_gains, self.model,
                                         inp.x_h.h, inp.x_h.phi, self.dt)
        if self.track == "position":
            point = inp.x_s if inp.point is None else inp.point
            th, dth, d2th, roll_ref, phi_t = position_theta(point, inp.t, inp.field, model,
                                                            self.track_weight)
            coll_ref = actuator_inverse(th, dth, d2th, model)
            g = self.lateral
            lat, lateral = pid_step(state.lateral, inp.x_s.y - inp.x_h.y, g.k_y, g.kd_y, g.ki_y,
                                self.dt)
            target = phi_t + self.track_weight * lat / model.g_h
        else:
            th, dth, d2th, roll_ref = self.reference_theta(inp, model)
            coll_ref = actuator_inverse(th, dth, d2th, model)
        if self.learned is not None:
            coll_ref, roll_ref = self.learned_sticks(state, inp, coll_ref, roll_ref, model)
        if self.adapt != "none":
            coll_ref, roll_ref = coll_ref + corr[0], roll_ref + corr[1]
        elif self.trim == "measured":
            coll_ref = coll_ref + state.trim
        catch = state.catch
        if self.catch_up:
            c, catch = catch_up_step(catch, th, dth, coll_ref, model, self.dt, self.catch_up,
                                     self.saturate)
            coll_ref = coll_ref + c
        s_coll, s_roll = law_scalings(self.law, model)
        obs = LawInput(inp.t, self.dt, inp.x_s, inp.x_h, inp.f1, inp.f2, coll_ref, roll_ref,
                       s_coll * (inp.f1 + inp.f2), s_roll * state.emulator.i2, d2z, target)
        law_state, sticks = self.law.step(state.law, obs)
        out = clip_sticks(sticks, obs, self.law, params, self.saturate)
        emu = advance_integral(state.emulator, inp.f1 - inp.f2, self.dt)
        if self.adapt != "none":
            ad = adapt_record(ad, inp.x_h.h, inp.x_h.phi, out.coll, out.roll)
            out = out._replace(estimate_bound=ad.at_bound)
        return LayerState(emu, law_state, lateral, ad, catch, state.trim), out
