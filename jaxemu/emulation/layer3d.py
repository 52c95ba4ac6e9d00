"""The emulation layer in three dimensions (docs/model.md section 14): the four reference
sticks, Eq. 10's emulator signals channel by channel with their double integrals, the
spacecraft's vertical acceleration, then the stick law (`laws3d`) and the stick limits.

    layer = EmulationLayer3D(make_law_3d("feedback", gains), model, desired)
    state = layer.init(x_s0, x_h0, params)
    state, out = layer.step(state, LayerInput3D(t, x_s, x_h, thrust, field, point), params)

Numbers (the law's, the emulator's `model`, the desired trajectory, the position-tracking
weight and the lateral gains) are leaves; inversion, reference, track, saturation and dt are
static.

track="position" (docs/model.md section 14.3; a law that closes its loop on the helicopter,
reference="spacecraft"): the reference sticks invert the helicopter's thrust vector along the
spacecraft's motion (`inversion3d.position_reference_sticks_3d`), and the law's roll and pitch
targets are the thrust vector's (phi_t, theta_t) plus the lateral PID's corrections: one
`LateralGains` PID on e_x = x_s - x_h and one on e_y = y_s - y_h give accelerations (a_x, a_y)
[m/s^2], turned into the frame of the spacecraft's yaw psi_s, a_f = cos psi_s a_x + sin psi_s
a_y, a_r = -sin psi_s a_x + cos psi_s a_y, and

    roll_target = phi_t + w a_r / g_h,   pitch_target = theta_t - w a_f / g_h

(positive roll tilts the thrust toward +y, positive pitch toward -x; w the track weight, as
in the plane: w = 0 is attitude tracking through the same path).

learned (beyond the paper, section 15; `jaxemu.emulation.learned3d`): a `LearnedFeedforward`
built for this layer (`LearnedFeedforward.spatial`, tag "3d") adds out_scale * mlp(features /
in_scale) to the four reference sticks after the inversion (either track) and before the
catch-up and the law's D terms; its features (`learned3d.spatial_features`) are the
spacecraft side's only, with the reference sticks as inverted. None (the default): none.

catch_up (beyond the paper, docs/model.md section 16.3; `jaxemu.emulation.catchup`): N > 0 adds,
over steps 0 .. N-1 (up to 2N-1 when it must stay inside the stick
limits), the stick sequence that brings the collective actuator from its known
start (theta_hover, at rest; section 14's helicopter starts as the planar one does) onto the
state the collective inversion assumes (either track), as in the plane; the yaw
feed-forward still cancels the torque of the reference's thrust. 0 (the default) leaves the
step as it was.
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax.numpy as jnp

from ..core.components import component, static
from ..core.options import (DEFAULT_LATERAL, LateralGains, as_lateral_gains, check_bool,
                            check_dt, check_inversion, check_options, check_reference,
                            check_track, check_track_weight)
from ..core.params import Params, validate_params
from ..plants.spacecraft3d import spacecraft3d_acceleration_z
from .catchup import catch_up_init, catch_up_step
from .emulator import EmulatorState, advance_integral, emulator_init, pid_init, pid_step
from .inversion import actuator_inverse
from .inversion3d import desired_theta_3d, field_theta_3d, position_theta_3d
from .laws import check_law, law_closes_loop
from .laws3d import LawInput3D, clip_sticks_3d, emulator_scalings_3d

__all__ = ["EmulationLayer3D", "LayerInput3D", "LayerState3D"]


class LayerState3D(NamedTuple):
    roll: EmulatorState     # int, int int (F1 - F2) [N s, N s^2]
    pitch: EmulatorState    # int, int int (F3 - F4)
    yaw: EmulatorState      # int, int int N [N m s, N m s^2]
    law: Any                # the stick law's state
    lateral: Any = ()       # the lateral PIDs on e_x, e_y (track="position")
    catch: Any = ()         # the collective catch-up (catch_up > 0)


class LayerInput3D(NamedTuple):
    """What the 3-D emulation layer reads at step k."""
    t: Any                    # t_k [s]
    x_s: Any                  # SpacecraftState3D at t_k
    x_h: Any                  # HelicopterState3D at t_k as measured
    thrust: Any               # this step's clipped (F1, F2, F3, F4, N) [N, N m]
    field: Callable | None = None   # closed-loop field (reference="spacecraft")
    point: Any = None               # the LoopPoint it acts on (default: x_s)


@component
class EmulationLayer3D:
    """The 3-D stick `law` (`laws3d.make_law_3d`), the emulator's `model` (a `Params`), the
    `desired` trajectory it inverts with `reference="desired"` (a `HeldTrajectory3D`; None
    for "spacecraft"), the position-tracking weight and `lateral` gains (track="position"),
    the `inversion`, `reference`, `track`, stick `saturate`, the step `dt` [s] and the
    collective `catch_up` [steps] (0: none), the `learned` feed-forward (a 3-D
    `LearnedFeedforward`; None: none; with it `desired` is the scenario's desired trajectory
    if it has one: a feature)."""

    law: Any
    model: Params
    desired: Any = None
    track_weight: Any = 1.0
    lateral: LateralGains = DEFAULT_LATERAL
    learned: Any = None
    inversion: str = static("linear")
    reference: str = static("desired")
    track: str = static("attitude")
    saturate: bool = static(True)
    dt: float = static(0.01)
    catch_up: int = static(0)

    def check(self) -> "EmulationLayer3D":
        check_inversion(self.inversion), check_reference(self.reference)
        check_options({"inversion": self.inversion, "reference": self.reference,
                       "track": self.track, "catch_up": self.catch_up})
        check_bool("saturate", self.saturate), check_dt(self.dt), check_law(self.law)
        check_track(self.track), check_track_weight(self.track_weight)
        as_lateral_gains(self.lateral)
        validate_params(self.model, "model")
        if self.reference == "desired" and self.desired is None:
            raise ValueError('reference="desired" needs a desired trajectory to invert')
        if self.learned is not None:            # equinox only when a network is used
            from .learned import check_learned
            from .learned3d import SPATIAL_LEARNED
            check_learned(self.learned, **SPATIAL_LEARNED)
        if self.track == "position" and (self.reference != "spacecraft"
                                         or not law_closes_loop(self.law)):
            raise ValueError('track="position" inverts the spacecraft\'s simulated motion and '
                             'closes its loop on the helicopter: it needs reference="spacecraft" '
                             'and mode="feedback" (or a law that closes its loop)')
        return self

    def init(self, x_s0, x_h0, params: Params) -> LayerState3D:
        z = emulator_init(x_s0.z)
        lateral = (pid_init(x_s0.z), pid_init(x_s0.z)) if self.track == "position" else ()
        catch = catch_up_init(self.catch_up, x_s0.z.dtype, self.saturate) if self.catch_up else ()
        return LayerState3D(z, z, z, self.law.init(params, self.model), lateral, catch)

    def reference_theta(self, inp: LayerInput3D):
        """(theta_ref, theta_ref', theta_ref'', (roll, pitch, yaw reference sticks)) at t_k
        (`inversion3d`), inverting the law's `model`."""
        if self.reference == "spacecraft":
            point = inp.x_s if inp.point is None else inp.point
            return field_theta_3d(point, inp.t, inp.field, self.model, self.inversion)
        return desired_theta_3d(self.desired, inp.t, self.model, self.inversion)

    def reference_sticks(self, inp: LayerInput3D):
        """The four reference sticks at t_k (`inversion3d`), inverting the law's `model`."""
        th, dth, d2th, rest = self.reference_theta(inp)
        return (actuator_inverse(th, dth, d2th, self.model), *rest)

    def position_targets(self, state: LayerState3D, inp: LayerInput3D):
        """track="position": (theta_ref, theta_ref', theta_ref'', the other three reference
        sticks), the lateral PIDs' new state and the (roll, pitch) targets of the module
        docstring."""
        point = inp.x_s if inp.point is None else inp.point
        *refs, phi_t, theta_t = position_theta_3d(point, inp.t, inp.field, self.model,
                                                  self.track_weight)
        g, (s_x, s_y) = self.lateral, state.lateral
        a_x, s_x = pid_step(s_x, inp.x_s.x - inp.x_h.x, g.k_y, g.kd_y, g.ki_y, self.dt)
        a_y, s_y = pid_step(s_y, inp.x_s.y - inp.x_h.y, g.k_y, g.kd_y, g.ki_y, self.dt)
        c, s = jnp.cos(inp.x_s.psi), jnp.sin(inp.x_s.psi)
        w = self.track_weight / self.model.g_h
        targets = (phi_t + w * (-s * a_x + c * a_y), theta_t - w * (c * a_x + s * a_y))
        return tuple(refs), (s_x, s_y), targets

    def learned_sticks(self, state: LayerState3D, inp: LayerInput3D, refs) -> tuple:
        """The four reference sticks `refs` plus the learned correction (section 15) on the
        3-D features (`learned3d.spatial_features`)."""
        from .learned3d import spatial_features
        feats = spatial_features(inp.t, inp.x_s, inp.thrust, refs, state.roll, state.pitch,
                                 state.yaw, self.desired)
        corr = self.learned(feats)
        return tuple(r + corr[..., i] for i, r in enumerate(refs))

    def step(self, state: LayerState3D, inp: LayerInput3D, params: Params):
        f1, f2, f3, f4, n = inp.thrust
        d2z = spacecraft3d_acceleration_z(inp.x_s, inp.thrust, params)
        lateral, targets, catch = state.lateral, (None, None), state.catch
        if self.track == "position":
            (th, dth, d2th, rest), lateral, targets = self.position_targets(state, inp)
        else:
            th, dth, d2th, rest = self.reference_theta(inp)
        coll_ref = actuator_inverse(th, dth, d2th, self.model)
        if self.learned is not None:
            coll_ref, *rest = self.learned_sticks(state, inp, (coll_ref, *rest))
        if self.catch_up:
            c, catch = catch_up_step(catch, th, dth, coll_ref, self.model, self.dt,
                                     self.catch_up, self.saturate)
            coll_ref = coll_ref + c
        refs = (coll_ref, *rest)
        s_c, s_r, s_p, s_y = emulator_scalings_3d(self.model,
                                                  getattr(self.law, "unit_scalings", False))
        obs = LawInput3D(inp.t, self.dt, inp.x_s, inp.x_h, f1, f2, f3, f4, n, *refs,
                         s_c * (f1 + f2 + f3 + f4), s_r * state.roll.i2, s_p * state.pitch.i2,
                         s_y * state.yaw.i2, d2z, *targets)
        law_state, sticks = self.law.step(state.law, obs)
        out = clip_sticks_3d(sticks, obs, self.law, params, self.saturate)
        new = LayerState3D(advance_integral(state.roll, f1 - f2, self.dt),
                           advance_integral(state.pitch, f3 - f4, self.dt),
                           advance_integral(state.yaw, n, self.dt), law_state, lateral, catch)
        return new, out
