"""Spacecraft plant (Eq. 4, 5), its landing controller (Eq. 6) and thruster mixing.

State `x_s = (h, w, phi, p, y, v_y)`: altitude [m], upward body-axis velocity [m/s], roll [rad],
roll rate [rad/s], lateral position [m] and velocity [m/s]. Inputs: thrusts (F1, F2) [N].
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax.numpy as jnp

from ..core.components import component, static
from ..core.integrate import rk4_step
from ..core.params import Params

__all__ = ["SpacecraftState", "SpacecraftOutput", "spacecraft_dynamics",
           "thrust_to_wrench", "wrench_to_thrust", "clip_thrust", "spacecraft_acceleration_z",
           "spacecraft_advance", "spacecraft_step", "spacecraft_at_rest", "Spacecraft"]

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


def spacecraft_at_rest(h0, phi0, params: Params, y0=0.0) -> SpacecraftState:
    """At rest at altitude h0 [m], roll phi0 [rad], lateral position y0 [m]."""
    h0 = jnp.asarray(h0) + 0.0 * params.g_s
    z = 0.0 * h0
    return SpacecraftState(h0, z, jnp.asarray(phi0) + z, z, jnp.asarray(y0) + z, z)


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


def spacecraft_acceleration_z(x: SpacecraftState, f1, f2, params: Params):
    """Eq. 15's d2z_s/dt2 = -cos(phi) (-g_s cos(phi) + (F1+F2)/m_s) [m/s^2, positive down].

    docs/model.md section 5 [decision]: -(dw/dt) cos(phi) from Eq. 4, the w sin(phi) p term dropped.
    """
    c = jnp.cos(x.phi)
    return -c * (-params.g_s * c + (f1 + f2) / params.m_s)


def spacecraft_advance(x: SpacecraftState, f1, f2, params: Params, dt) -> SpacecraftState:
    """One RK4 step of the plant with the thrusts held (open loop, e.g. recorded thrust)."""
    return rk4_step(spacecraft_dynamics, x, (f1, f2), params, dt)


def spacecraft_step(x: SpacecraftState, t, params: Params, *, dt, controller: Controller):
    """Scan body with a stateless controller `(t, x_s, params) -> (F1, F2)`: controller at
    t_k, thruster limits, RK4 over [t_k, t_k + dt]. Returns `(x_next, SpacecraftOutput(f1,
    f2))`, the clipped thrusts held over the step. (The closed loop uses `Spacecraft`.)
    """
    f1, f2 = clip_thrust(*controller(t, x, params), params)
    return spacecraft_advance(x, f1, f2, params, dt), SpacecraftOutput(f1, f2)


@component
class Spacecraft:
    """The spacecraft plant as a component (docs/model.md sections 2 and 6): `step(x_s, (F1, F2),
    params) -> (x_next, x_s)` advances over one step `dt` [s] with the clipped thrusts held."""

    dt: float = static(0.01)

    def init(self, h0, phi0, params: Params, y0=0.0) -> SpacecraftState:
        return spacecraft_at_rest(h0, phi0, params, y0)

    def step(self, x: SpacecraftState, thrust, params: Params):
        return spacecraft_advance(x, thrust[0], thrust[1], params, self.dt), x
