"""Three-dimensional spacecraft plant, thruster mixing and the extended Eq. 6 controller
(docs/model.md section 14).

State `SpacecraftState3D(x, y, z, vx, vy, vz, phi, theta, psi, p, q, r)`: inertial position [m]
and velocity [m/s], north-east-down (`z` and `vz` point down, unlike the planar states' altitude
and upward velocities), Z-Y-X Euler angles [rad] and body rates [rad/s]. Inputs
`(F1, F2, F3, F4, N)`: four thrusts [N] along the body's upward axis, `F1, F2` on the roll arms
(`L = arm (F1 - F2)`), `F3, F4` on the pitch arms (`M = arm (F3 - F4)`, positive nose up), and a
reaction-control yaw torque `N` [N m]:

    Z = F1 + F2 + F3 + F4
    dv/dt = -(Z/m_s) b3 + g_s e3                       (b3: `kinematics.thrust_axis`)
    ixx_s dp/dt = L + (iyy_s - izz_s) q r
    iyy_s dq/dt = M + (izz_s - ixx_s) r p
    izz_s dr/dt = N + (ixx_s - iyy_s) p q
    Euler-angle rates from (p, q, r) as `kinematics.euler_rates`.

In the plane this is the exact rigid body; the planar model of section 2 is its
small-perturbation form and stays the planar model.
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax.numpy as jnp

from ..core.components import component, static
from ..core.integrate import rk4_step
from ..core.params import Params
from .kinematics import euler_rates, thrust_axis

__all__ = ["SpacecraftState3D", "SpacecraftOutput3D", "spacecraft3d_dynamics",
           "thrust_to_wrench_3d", "wrench_to_thrust_3d", "clip_thrust_3d",
           "spacecraft3d_acceleration_z", "clipped_rhs_3d", "spacecraft3d_advance", "spacecraft3d_step",
           "spacecraft3d_at_rest", "Spacecraft3D", "TrajectoryController3D",
           "trajectory_controller_3d"]

Controller3D = Callable[[Any, "SpacecraftState3D", Params], tuple]


class SpacecraftState3D(NamedTuple):
    """The spacecraft's 12 states (docs/model.md section 14), inertial NED position/velocity."""
    x: Any       # north position [m]
    y: Any       # east position [m]
    z: Any       # down position [m] (= -altitude h)
    vx: Any      # north velocity [m/s]
    vy: Any      # east velocity [m/s]
    vz: Any      # down velocity [m/s] (= -climb rate)
    phi: Any     # roll [rad] (Z-Y-X Euler angle; positive right wing down)
    theta: Any   # pitch [rad] (positive nose up)
    psi: Any     # yaw [rad]
    p: Any       # body roll rate [rad/s]
    q: Any       # body pitch rate [rad/s]
    r: Any       # body yaw rate [rad/s]


class SpacecraftOutput3D(NamedTuple):
    """The clipped inputs held over a step."""
    f1: Any      # thruster 1 (roll arm +arm) [N]
    f2: Any      # thruster 2 (roll arm -arm) [N]
    f3: Any      # thruster 3 (pitch arm, nose up) [N]
    f4: Any      # thruster 4 (pitch arm, nose down) [N]
    n_yaw: Any   # reaction-control yaw torque [N m]


def spacecraft3d_at_rest(h0, phi0, pitch0, params: Params, x0=0.0, y0=0.0,
                         psi0=0.0) -> SpacecraftState3D:
    """At rest at altitude h0 [m] (z = -h0), roll phi0, pitch pitch0, yaw psi0 [rad], at
    (x0, y0) [m] (docs/model.md section 14: x = y = 0 and yaw 0 for a landing)."""
    h0 = jnp.asarray(h0) + 0.0 * params.g_s
    o = 0.0 * h0
    return SpacecraftState3D(jnp.asarray(x0) + o, jnp.asarray(y0) + o, -h0, o, o, o,
                             jnp.asarray(phi0) + o, jnp.asarray(pitch0) + o,
                             jnp.asarray(psi0) + o, o, o, o)


def thrust_to_wrench_3d(f1, f2, f3, f4, params: Params):
    """Z = F1 + F2 + F3 + F4 [N], L = arm (F1 - F2), M = arm (F3 - F4) [N m] (section 14)."""
    return f1 + f2 + f3 + f4, params.arm * (f1 - f2), params.arm * (f3 - f4)


def wrench_to_thrust_3d(Z, L, M, params: Params):
    """Section 14's mixing: F1, F2 = Z/4 +- L/(2 arm); F3, F4 = Z/4 +- M/(2 arm) [N]."""
    q, a2 = Z / 4.0, 2.0 * params.arm
    return q + L / a2, q - L / a2, q + M / a2, q - M / a2


def clip_thrust_3d(u, params: Params):
    """Each thrust clipped to [f_min, f_max], the yaw torque to [-n_max, n_max] (+-inf by
    default in `paper`: no limit). `u = (F1, F2, F3, F4, N)`; returns a `SpacecraftOutput3D`."""
    f1, f2, f3, f4, n = u
    c = lambda f: jnp.clip(f, params.f_min, params.f_max)
    return SpacecraftOutput3D(c(f1), c(f2), c(f3), c(f4),
                              jnp.clip(n, -params.n_max, params.n_max))


def spacecraft3d_dynamics(x: SpacecraftState3D, u, params: Params) -> SpacecraftState3D:
    """dx/dt of section 14's spacecraft for inputs u = (F1, F2, F3, F4, N), used as given
    (clip them first: `clip_thrust_3d`)."""
    f1, f2, f3, f4, n = u
    Z, L, M = thrust_to_wrench_3d(f1, f2, f3, f4, params)
    bx, by, bz = thrust_axis(x.phi, x.theta, x.psi)
    a = Z / params.m_s
    dphi, dtheta, dpsi = euler_rates(x.phi, x.theta, x.p, x.q, x.r)
    ixx, iyy, izz = params.ixx_s, params.iyy_s, params.izz_s
    return SpacecraftState3D(
        x=x.vx, y=x.vy, z=x.vz,
        vx=-a * bx, vy=-a * by, vz=-a * bz + params.g_s,
        phi=dphi, theta=dtheta, psi=dpsi,
        p=(L + (iyy - izz) * x.q * x.r) / ixx,
        q=(M + (izz - ixx) * x.r * x.p) / iyy,
        r=(n + (ixx - iyy) * x.p * x.q) / izz,
    )


def clipped_rhs_3d(x: SpacecraftState3D, u, params: Params) -> SpacecraftState3D:
    """dx/dt for the controller's inputs u = (F1, F2, F3, F4, N) after the limits
    (`clip_thrust_3d`): the closed-loop field's right-hand side."""
    return spacecraft3d_dynamics(x, clip_thrust_3d(u, params), params)


def spacecraft3d_acceleration_z(x: SpacecraftState3D, u, params: Params):
    """Section 14's d2z_s/dt2 = -(Z/m_s) cos phi cos theta + g_s [m/s^2, positive down], Z from
    this step's clipped thrusts u = (F1, F2, F3, F4, ...) (the exact vertical acceleration)."""
    Z = u[0] + u[1] + u[2] + u[3]
    return -(Z / params.m_s) * jnp.cos(x.phi) * jnp.cos(x.theta) + params.g_s


def spacecraft3d_advance(x: SpacecraftState3D, u, params: Params, dt) -> SpacecraftState3D:
    """One RK4 step (docs/model.md section 6) with the inputs u = (F1, F2, F3, F4, N) held."""
    return rk4_step(spacecraft3d_dynamics, x, tuple(u), params, dt)


def spacecraft3d_step(x: SpacecraftState3D, t, params: Params, *, dt, controller: Controller3D):
    """Scan body with a stateless controller `(t, x_s, params) -> (F1, F2, F3, F4, N)`:
    controller at t_k, limits (`clip_thrust_3d`), RK4 over [t_k, t_k + dt]. Returns
    `(x_next, SpacecraftOutput3D)`, the clipped inputs held over the step."""
    u = clip_thrust_3d(controller(t, x, params), params)
    return spacecraft3d_advance(x, u, params, dt), u


@component
class Spacecraft3D:
    """The three-dimensional spacecraft as a component (docs/model.md sections 14 and 6):
    `step(x_s, (F1, F2, F3, F4, N), params) -> (x_next, x_s)` advances over one step `dt` [s]
    with the (clipped) inputs held."""

    dt: float = static(0.01)

    def init(self, h0, phi0, pitch0, params: Params, x0=0.0, y0=0.0) -> SpacecraftState3D:
        return spacecraft3d_at_rest(h0, phi0, pitch0, params, x0, y0)

    def step(self, x: SpacecraftState3D, u, params: Params):
        return spacecraft3d_advance(x, u, params, self.dt), x


@component
class TrajectoryController3D:
    """Eq. 6 extended to three dimensions (docs/model.md section 14), tracking `desired` (a
    `Trajectory3D`, or any object with `height(t)`, `roll(t)` and `pitch(t)`), stateless:

        w_ref = ff dh_d/dt + k_z (h_d - h);  Z = m_s (k_w (w_ref - vh) + g_s) / (cos phi cos theta)
        p_ref = ff dphi_d/dt + k_phi (phi_d - phi);        L = ixx_s k_p (p_ref - p)
        q_ref = ff dtheta_d/dt + k_theta (theta_d - theta); M = iyy_s k_q (q_ref - q)
        r_ref = -k_psi psi;                                N = izz_s k_r (r_ref - r)
        F1, F2 = Z/4 +- L/(2 arm);  F3, F4 = Z/4 +- M/(2 arm)

    with h = -z, vh = -vz, the desired yaw 0, and the limits of `clip_thrust_3d` applied (each
    thrust to [f_min, f_max], N to [-n_max, n_max]); the plant recomputes Z, L, M from the
    clipped thrusts. The gains are the plants' `params`. Also callable as
    `(t, x_s, params) -> (F1, F2, F3, F4, N)`.
    """

    desired: Any

    def __call__(self, t, x: SpacecraftState3D, params: Params):
        hd, rd, pd = self.desired.height(t), self.desired.roll(t), self.desired.pitch(t)
        ff = params.feedforward
        w_ref = ff * hd.dh + params.k_z * (hd.h + x.z)
        Z = params.m_s * (params.k_w * (w_ref + x.vz) + params.g_s) \
            / (jnp.cos(x.phi) * jnp.cos(x.theta))
        p_ref = ff * rd.dphi + params.k_phi * (rd.phi - x.phi)
        L = params.ixx_s * params.k_p * (p_ref - x.p)
        q_ref = ff * pd.dtheta + params.k_theta * (pd.theta - x.theta)
        M = params.iyy_s * params.k_q * (q_ref - x.q)
        N = params.izz_s * params.k_r * (-params.k_psi * x.psi - x.r)
        return tuple(clip_thrust_3d((*wrench_to_thrust_3d(Z, L, M, params), N), params))

    def init(self, x_s0, params):
        return ()

    def step(self, state, t, x_s, params):
        return state, self(t, x_s, params)


def trajectory_controller_3d(traj) -> TrajectoryController3D:
    """Section 14's extended Eq. 6 tracking `traj`; callable as `(t, x_s, params) -> (F1, F2,
    F3, F4, N)` (clipped)."""
    return TrajectoryController3D(traj)
