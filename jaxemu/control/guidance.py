"""The built-in landing guidance of divert landings (docs/model.md section 11): a stateful controller.

ZEM/ZEV feedback guidance (Guo, Hawkins & Wie, J. Guidance Control Dyn. 36(1), 2013) in the
(y, h) plane, with gravity g = (0, -g_s) and the target (y_t, 0) at rest at tf:

    t_go = max(tf - t, t_go_min)
    ZEM  = r_f - (r + v t_go + g t_go^2 / 2),   ZEV = v_f - (v + g t_go)
    a    = 6 ZEM / t_go^2 - 2 ZEV / t_go                       (thrust acceleration)

r = (y, h), v = (v_y, w cos phi). The desired total acceleration A = a + g is turned into
a thrust and a roll demand through the spacecraft's own model (docs/model.md section 2): its heave is
d2h/dt2 = cos(phi) (Z/m_s - g_s cos(phi)) - w sin(phi) p and its lateral
d2y/dt2 = Z sin(phi)/m_s, so the roll demand solves A_y = tan(phi) (A_h + g_s cos^2 phi)
(three fixed-point steps from the thrust-vector direction), is clipped to +-roll_max and
rate-limited to roll_rate (the state); the thrust Z = m_s (A_h + g_s cos^2 phi + w sin(phi)
p) / cos(phi) uses the actual roll, so the vertical channel is exact. The attitude loop of
Eq. 6 (with the command rate as feed-forward), the mixing of Eq. 5 and the thruster limits
of docs/model.md section 2 (applied by the rollout) follow.

State: the rate-limited roll command, the latched target and the latch (the target moves to
y1 at the first step with t >= t_div and stays). Terminal phase: t_go never drops below
t_go_min (0.25 s), so the law stays finite as t -> tf.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from ..core.components import component, static

from ..core.params import Params
from ..plants.spacecraft import SpacecraftState, wrench_to_thrust

__all__ = ["DivertGuidance", "GuidanceState"]


class GuidanceState(NamedTuple):
    phi_cmd: Any      # rate-limited roll command [rad]
    target_y: Any     # the latched lateral target [m]
    diverted: Any     # True once t >= t_div has been seen


@component
class DivertGuidance:
    """ZEM/ZEV divert guidance for `landing` (see the module docstring).

    t_go_min [s]: floor of the time to go; roll_rate [rad/s]: rate limit of the roll command
    (the helicopter's roll follows at most k12 roll_max / k13 = 1.5 rad/s); roll_max [rad]:
    limit of the roll command; dt [s] (static): the step the rate limit acts over."""

    landing: Any
    t_go_min: Any = 0.25
    roll_rate: Any = 1.0
    roll_max: Any = 0.6
    dt: float = static(0.01)

    def init(self, x_s0: SpacecraftState, params: Params) -> GuidanceState:
        z = 0.0 * x_s0.h
        return GuidanceState(x_s0.phi + z, z, jnp.zeros(jnp.shape(z), bool))

    def commands(self, state: GuidanceState, t, x: SpacecraftState, params: Params):
        """(new state, Z [N], phi_cmd [rad], dphi_cmd/dt [rad/s])."""
        ld, g = self.landing, params.g_s
        diverted = state.diverted | (t >= ld.t_div)
        target = jnp.where(diverted & ~state.diverted, ld.y1, state.target_y)
        t_go = jnp.maximum(ld.tf - t, self.t_go_min)
        c, s = jnp.cos(x.phi), jnp.sin(x.phi)
        v_h = x.w * c
        zem_y, zev_y = target - (x.y + x.v_y * t_go), -x.v_y
        zem_h = -(x.h + v_h * t_go - 0.5 * g * t_go**2)
        zev_h = -(v_h - g * t_go)
        a_y = 6.0 * zem_y / t_go**2 - 2.0 * zev_y / t_go
        A_h = 6.0 * zem_h / t_go**2 - 2.0 * zev_h / t_go - g
        phi = jnp.arctan2(a_y, A_h + g)
        for _ in range(3):                   # A_y = tan(phi) (A_h + g cos^2 phi)
            phi = jnp.arctan2(a_y, A_h + g * jnp.cos(phi) ** 2)
        phi_des = jnp.clip(phi, -self.roll_max, self.roll_max)
        step = self.roll_rate * self.dt
        phi_cmd = state.phi_cmd + jnp.clip(phi_des - state.phi_cmd, -step, step)
        Z = params.m_s * (A_h + g * c**2 + x.w * s * x.p) / c
        return (GuidanceState(phi_cmd, target, diverted), Z, phi_cmd,
                (phi_cmd - state.phi_cmd) / self.dt)

    def step(self, state: GuidanceState, t, x: SpacecraftState, params: Params):
        new, Z, phi_cmd, dphi_cmd = self.commands(state, t, x, params)
        p_ref = params.feedforward * dphi_cmd + params.k_phi * (phi_cmd - x.phi)
        L = params.ixx_s * params.k_p * (p_ref - x.p)
        return new, wrench_to_thrust(Z, L, params)
