"""The three-dimensional closed loop (docs/model.md sections 6 and 14): the component the
rollout engine (`jaxemu.engine.loop.rollout`) scans, with the planar loop's step order

    controller -> thruster limits -> stick law (4 channels) -> both plants (`SpatialPair`)

and its records (`StepRecord3D`, `FinalSample3D`) for the 3-D observers
(`jaxemu.engine.observers3d`). The engine's `rollout` is the planar one: it asks the loop for
its failure check (`step_code`, `final_code`), so no engine module branches on the dimension.
"""
from __future__ import annotations

from typing import Any, NamedTuple

from ..control.controller import LoopPoint, closed_loop_field
from ..core.components import component, static
from ..core.params import Params
from ..emulation.layer3d import EmulationLayer3D, LayerInput3D
from ..plants.disturbance import NoDisturbance
from ..plants.pair3d import SpatialPair
from ..plants.spacecraft3d import clipped_rhs_3d
from .loop import LoopBase, LoopState
from .metrics3d import step_status_3d

__all__ = ["SpatialLoop", "StepRecord3D", "FinalSample3D"]


class StepRecord3D(NamedTuple):
    """Everything of step k (states at t_k, before the step)."""
    k: Any
    t: Any
    x_s: Any           # SpacecraftState3D
    x_h: Any           # HelicopterState3D (true state)
    thrust: Any        # clipped (F1, F2, F3, F4, N) [N, N m]
    sticks: Any        # EmulatorOutput3D
    z_d: Any           # desired z [m] (= z_s without a desired trajectory)
    phi_d: Any         # desired roll [rad]
    theta_d: Any       # desired pitch [rad]
    valid: Any
    valid_input: Any


class FinalSample3D(NamedTuple):
    t: Any
    x_s: Any
    x_h: Any
    z_d: Any
    phi_d: Any
    theta_d: Any
    valid: Any


@component
class SpatialLoop(LoopBase):
    """One 3-D landing: controller (returns (F1, F2, F3, F4, N)), the 3-D stick law layer
    (`EmulationLayer3D`), the spacecraft's initial `SpacecraftState3D`, the landing's own
    step count, the desired trajectory (None: none), the disturbance, the helicopter's initial
    offset (dh0 [m] up, dphi0 [rad]), the plant pair and dt [s] (static)."""

    controller: Any
    stick_law: EmulationLayer3D
    x_s0: Any
    n_own: Any
    desired: Any = None
    disturbance: Any = NoDisturbance()
    dh0: Any = 0.0
    dphi0: Any = 0.0
    plants: Any = SpatialPair()
    dt: float = static(0.01)

    def desired_at(self, t, x_s):
        """(z_d, phi_d, theta_d) at t; the spacecraft's own without a desired trajectory."""
        if self.desired is None:
            return x_s.z, x_s.phi, x_s.theta
        return -self.desired.height(t).h, self.desired.roll(t).phi, self.desired.pitch(t).theta

    def step(self, state: LoopState, k, params: Params):
        t = self.times(k)
        x_s, x_h = state.spacecraft, state.helicopter
        c_state, thrust = self.controller.step(state.controller, t, x_s, params)
        thrust = self.plants.clip(thrust, params)
        d_state, d = self.disturbance.step(state.disturbance, k, params)
        field = point = None
        if self.stick_law.reference == "spacecraft":
            field = closed_loop_field(self.controller, state.controller, params, self.dt,
                                      rhs=clipped_rhs_3d)
            point = LoopPoint(x_s, state.controller)
        e_state, out = self.stick_law.step(
            state.emulator, LayerInput3D(t, x_s, self.plants.measured(x_h, d), thrust, field,
                                         point), params)
        x_s1, x_h1 = self.plants.advance(x_s, x_h, thrust, out.sticks, d, params)
        rec = StepRecord3D(k, t, x_s, x_h, thrust, out, *self.desired_at(t, x_s),
                           self.valid_state(k), self.valid_input(k))
        return LoopState(x_s1, x_h1, e_state, c_state, d_state), rec

    def step_code(self, rec: StepRecord3D):
        return step_status_3d(rec.x_s, rec.x_h, rec.valid,
                              (*rec.thrust, *rec.sticks.sticks, rec.sticks.excess),
                              rec.valid_input)

    def final_code(self, final: FinalSample3D):
        return step_status_3d(final.x_s, final.x_h, final.valid)

    def final(self, state: LoopState, n: int) -> FinalSample3D:
        t = self.times(n)
        return FinalSample3D(t, state.spacecraft, state.helicopter,
                             *self.desired_at(t, state.spacecraft), self.valid_state(n))
