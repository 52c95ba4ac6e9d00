"""Spacecraft plant (Eq. 4, 5), its landing controller (Eq. 6) and thruster mixing.

State `x_s = (h, w, phi, p, y, v_y)`: altitude [m], upward body-axis velocity [m/s], roll [rad],
roll rate [rad/s], lateral position [m] and velocity [m/s]. Inputs: thrusts (F1, F2) [N].
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax.numpy as jnp

from .integrate import rk4_step
from .params import Params
from .trajectory import Trajectory

__all__ = ["SpacecraftState", "SpacecraftOutput", "spacecraft_dynamics", "spacecraft_init",
           "thrust_to_wrench", "wrench_to_thrust", "clip_thrust", "trajectory_controller",
           "spacecraft_acceleration_z", "spacecraft_advance", "spacecraft_step"]

Controller = Callable[[Any, "SpacecraftState", Params], tuple]


class SpacecraftState(NamedTuple):
    h: Any      # altitude [m] (= -z)
    w: Any      # upward body-axis velocity [m/s]
    phi: Any    # roll [rad]
    p: Any      # roll rate [rad/s]
    y: Any      # lateral position [m]
    v_y: Any    # lateral velocity [m/s]


class SpacecraftOutput(NamedTuple):
    f1: Any      # clipped thrust of thruster 1 [N]
    f2: Any      # clipped thrust of thruster 2 [N]
    d2z: Any     # Eq. 15's d2z_s/dt2 [m/s^2], positive down


def spacecraft_init(traj: Trajectory, params: Params) -> SpacecraftState:
    """At rest at the trajectory's start (SPEC section 6)."""
    h0 = -jnp.asarray(traj.z0) + 0.0 * params.g_s
    z = 0.0 * h0
    return SpacecraftState(h0, z, jnp.asarray(traj.phi0) + z, z, z, z)


def thrust_to_wrench(f1, f2, params: Params):
    """Eq. 5: Z = F1 + F2 [N], L = alpha F1 + beta F2 [N m]."""
    return f1 + f2, params.alpha * f1 + params.beta * f2


def wrench_to_thrust(Z, L, params: Params):
    """Eq. 5 inverted: thrusts (F1, F2) [N] that produce force Z and moment L."""
    a, b = params.alpha, params.beta
    return (L - b * Z) / (a - b), (a * Z - L) / (a - b)


def clip_thrust(f1, f2, params: Params):
    """Per-thruster limits [f_min, f_max] (+-inf by default: no limit)."""
    return (jnp.clip(f1, params.f_min, params.f_max), jnp.clip(f2, params.f_min, params.f_max))


def spacecraft_dynamics(x: SpacecraftState, u, params: Params) -> SpacecraftState:
    """dx/dt of Eq. 4 (theta = 0) with the lateral channel, for thrusts u = (F1, F2)."""
    Z, L = thrust_to_wrench(u[0], u[1], params)
    c, s = jnp.cos(x.phi), jnp.sin(x.phi)
    return SpacecraftState(
        h=x.w * c,
        w=-params.g_s * c + Z / params.m_s,
        phi=x.p,
        p=L / params.ixx_s,
        y=x.v_y,
        v_y=Z * s / params.m_s,
    )


def trajectory_controller(traj: Trajectory) -> Controller:
    """The multi-stage P controller of Eq. 6 / Figure 2 tracking `traj`, as `(t, x_s, params)`.

    w_ref = ff dh_d/dt + k_z (h_d - h);    Z = k_w m_s (w_ref - w) + m_s g_s cos(phi)
    p_ref = ff dphi_d/dt + k_phi (phi_d - phi);  L = ixx_s k_p (p_ref - p)
    Returns the unclipped (F1, F2) of Eq. 5 inverted.
    """
    def controller(t, x: SpacecraftState, params: Params):
        hd, rd = traj.height(t), traj.roll(t)
        ff = params.feedforward
        w_ref = ff * hd.dh + params.k_z * (hd.h - x.h)
        Z = params.k_w * params.m_s * (w_ref - x.w) + params.m_s * params.g_s * jnp.cos(x.phi)
        p_ref = ff * rd.dphi + params.k_phi * (rd.phi - x.phi)
        L = params.ixx_s * params.k_p * (p_ref - x.p)
        return wrench_to_thrust(Z, L, params)

    return controller


def spacecraft_acceleration_z(x: SpacecraftState, f1, f2, params: Params):
    """Eq. 15's d2z_s/dt2 = -cos(phi) (-g_s cos(phi) + (F1+F2)/m_s) [m/s^2, positive down].

    SPEC section 5 [decision]: -(dw/dt) cos(phi) from Eq. 4, the w sin(phi) p term dropped.
    """
    c = jnp.cos(x.phi)
    return -c * (-params.g_s * c + (f1 + f2) / params.m_s)


def spacecraft_advance(x: SpacecraftState, f1, f2, params: Params, dt) -> SpacecraftState:
    """One RK4 step of the plant with the thrusts held (open loop, e.g. recorded thrust)."""
    return rk4_step(spacecraft_dynamics, x, (f1, f2), params, dt)


def spacecraft_step(x: SpacecraftState, t, params: Params, *, dt, controller: Controller):
    """Scan body: controller at t_k, thruster limits, RK4 over [t_k, t_k + dt].

    Returns `(x_next, SpacecraftOutput(f1, f2, d2z))` where f1, f2 are the clipped thrusts
    held over the step and d2z the Eq. 15 acceleration at t_k.
    """
    f1, f2 = controller(t, x, params)
    f1, f2 = clip_thrust(f1, f2, params)
    out = SpacecraftOutput(f1, f2, spacecraft_acceleration_z(x, f1, f2, params))
    return spacecraft_advance(x, f1, f2, params, dt), out
