"""The built-in landing guidance of 3-D divert landings (docs/model.md section 14, "Divert in
3-D"): a stateful controller returning (F1, F2, F3, F4, N), the planar `DivertGuidance`
(docs/model.md section 11) carried to both horizontal axes.

ZEM/ZEV feedback guidance (Guo, Hawkins & Wie, J. Guidance Control Dyn. 36(1), 2013) in the
inertial north-east-down frame, gravity g = (0, 0, g_s), the target (x_t, y_t, 0) at rest at tf:

    t_go = max(tf - t, t_go_min)
    ZEM  = r_f - (r + v t_go + g t_go^2 / 2),   ZEV = v_f - (v + g t_go)
    a    = 6 ZEM / t_go^2 - 2 ZEV / t_go                       (thrust acceleration, NED)

r = (x, y, z), v = (vx, vy, vz). The thrust acceleration is -(Z/m_s) b3 (section 14), so the
demanded thrust axis is b3 = -a/|a|. In the frame turned by the spacecraft's yaw psi,
(a_f, a_r) = (cos psi a_x + sin psi a_y, -sin psi a_x + cos psi a_y), a_up = -a_z, and b3 there is
(sin theta cos phi, -sin phi, cos theta cos phi), so the attitude demand is

    phi_des = atan2(a_r, sqrt(a_f^2 + a_up^2)),   theta_des = atan2(-a_f, a_up)

each clipped to +-tilt_max and rate-limited to tilt_rate (the state: the commands). The thrust
Z = -m_s a_z / (cos phi cos theta) uses the actual attitude, so the vertical channel is exact
(dvz/dt = -(Z/m_s) cos phi cos theta + g_s = a_z + g_s). Then section 14's extended Eq. 6 with
the commands in place of the desired lines (the command rates as feed-forward) and the yaw held
at 0:

    p_ref = ff dphi_cmd/dt + k_phi (phi_cmd - phi);        L = ixx_s k_p (p_ref - p)
    q_ref = ff dtheta_cmd/dt + k_theta (theta_cmd - theta); M = iyy_s k_q (q_ref - q)
    r_ref = -k_psi psi;                                    N = izz_s k_r (r_ref - r)
    F1, F2 = Z/4 +- L/(2 arm);  F3, F4 = Z/4 +- M/(2 arm)

each thrust clipped to [f_min, f_max] and N to [-n_max, n_max] (`clip_thrust_3d`).

State: the two rate-limited commands, the latched target and the latch (the target moves to
(x1, y1) at the first step with t >= t_div and stays). Terminal phase: t_go never drops below
t_go_min (0.25 s), so the law stays finite as t -> tf.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from ..core.components import component, static
from ..core.params import Params
from ..plants.spacecraft3d import SpacecraftState3D, clip_thrust_3d, wrench_to_thrust_3d

__all__ = ["DivertGuidance3D", "GuidanceState3D"]


class GuidanceState3D(NamedTuple):
    phi_cmd: Any      # rate-limited roll command [rad]
    theta_cmd: Any    # rate-limited pitch command [rad]
    target_x: Any     # the latched target, north [m]
    target_y: Any     # east [m]
    diverted: Any     # True once t >= t_div has been seen


def _rate_limited(cmd, demand, lim, step):
    return cmd + jnp.clip(jnp.clip(demand, -lim, lim) - cmd, -step, step)


@component
class DivertGuidance3D:
    """ZEM/ZEV divert guidance in 3-D for `landing` (a `DivertLanding3D`; see the module
    docstring).

    t_go_min [s]: floor of the time to go; tilt_rate [rad/s]: rate limit of the roll and pitch
    commands; tilt_max [rad]: limit of each command; dt [s] (static): the step the rate limit
    acts over. The defaults are the planar law's (roll_rate 1 rad/s, roll_max 0.6 rad)."""

    landing: Any
    t_go_min: Any = 0.25
    tilt_rate: Any = 1.0
    tilt_max: Any = 0.6
    dt: float = static(0.01)

    def init(self, x_s0: SpacecraftState3D, params: Params) -> GuidanceState3D:
        z = 0.0 * x_s0.z
        return GuidanceState3D(x_s0.phi + z, x_s0.theta + z, z, z,
                               jnp.zeros(jnp.shape(z), bool))

    def acceleration(self, tx, ty, t, x: SpacecraftState3D, params: Params):
        """The ZEM/ZEV thrust acceleration (a_x, a_y, a_z) [m/s^2, NED] toward (tx, ty, 0)."""
        g = params.g_s
        t_go = jnp.maximum(self.landing.tf - t, self.t_go_min)
        zem = (tx - (x.x + x.vx * t_go), ty - (x.y + x.vy * t_go),
               -(x.z + x.vz * t_go + 0.5 * g * t_go**2))
        zev = (-x.vx, -x.vy, -(x.vz + g * t_go))
        return tuple(6.0 * m / t_go**2 - 2.0 * v / t_go for m, v in zip(zem, zev))

    def commands(self, state: GuidanceState3D, t, x: SpacecraftState3D, params: Params):
        """(new state, Z [N], (phi_cmd, theta_cmd) [rad], their rates [rad/s])."""
        ld = self.landing
        diverted = state.diverted | (t >= ld.t_div)
        new = diverted & ~state.diverted
        tx = jnp.where(new, ld.x1, state.target_x)
        ty = jnp.where(new, ld.y1, state.target_y)
        ax, ay, az = self.acceleration(tx, ty, t, x, params)
        c, s = jnp.cos(x.psi), jnp.sin(x.psi)
        a_f, a_r, a_up = c * ax + s * ay, -s * ax + c * ay, -az
        phi_des = jnp.arctan2(a_r, jnp.sqrt(a_f**2 + a_up**2))
        theta_des = jnp.arctan2(-a_f, a_up)
        step = self.tilt_rate * self.dt
        phi_cmd = _rate_limited(state.phi_cmd, phi_des, self.tilt_max, step)
        theta_cmd = _rate_limited(state.theta_cmd, theta_des, self.tilt_max, step)
        Z = -params.m_s * az / (jnp.cos(x.phi) * jnp.cos(x.theta))
        rates = ((phi_cmd - state.phi_cmd) / self.dt, (theta_cmd - state.theta_cmd) / self.dt)
        return (GuidanceState3D(phi_cmd, theta_cmd, tx, ty, diverted), Z,
                (phi_cmd, theta_cmd), rates)

    def step(self, state: GuidanceState3D, t, x: SpacecraftState3D, params: Params):
        new, Z, (phi_cmd, theta_cmd), (dphi, dtheta) = self.commands(state, t, x, params)
        ff = params.feedforward
        p_ref = ff * dphi + params.k_phi * (phi_cmd - x.phi)
        L = params.ixx_s * params.k_p * (p_ref - x.p)
        q_ref = ff * dtheta + params.k_theta * (theta_cmd - x.theta)
        M = params.iyy_s * params.k_q * (q_ref - x.q)
        N = params.izz_s * params.k_r * (-params.k_psi * x.psi - x.r)
        return new, tuple(clip_thrust_3d((*wrench_to_thrust_3d(Z, L, M, params), N), params))
