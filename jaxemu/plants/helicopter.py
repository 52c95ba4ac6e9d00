"""Helicopter plant: collective actuator and rotor thrust (Eq. 7), planar rigid body with the
roll/heave coupling, roll dynamics (Eq. 9), and the linear transfer functions (Eq. 8, 9).

State `x_h = (h, v, phi, p, theta0, dtheta0, y, v_y)`: altitude [m], climb rate [m/s], roll
[rad], roll rate [rad/s], collective blade pitch [rad] and its rate [rad/s], lateral position
[m] and velocity [m/s]. Inputs: sticks (delta_coll, delta_roll) [rad of blade-pitch command].
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from ..core.components import component, static
from ..core.integrate import rk4_step
from ..core.params import Params

__all__ = ["HelicopterState", "Sticks", "Wind", "HelicopterInput", "helicopter_dynamics",
           "helicopter_init", "rotor_thrust", "trim_stick", "helicopter_step",
           "transfer_functions", "Helicopter"]


class HelicopterState(NamedTuple):
    h: Any        # altitude [m]
    v: Any        # climb rate [m/s]
    phi: Any      # roll [rad]
    p: Any        # roll rate [rad/s]
    theta0: Any   # collective blade pitch [rad]
    dtheta0: Any  # its rate [rad/s]
    y: Any        # lateral position [m]
    v_y: Any      # lateral velocity [m/s]


class Sticks(NamedTuple):
    coll: Any   # collective stick delta_coll [rad]
    roll: Any   # roll cyclic delta_roll [rad]


class Wind(NamedTuple):
    """Air-mass velocity at the helicopter (gusts; 0 in the model's model)."""
    w: Any = 0.0   # upward [m/s]
    v: Any = 0.0   # towards +y [m/s]


class HelicopterInput(NamedTuple):
    """What the helicopter is driven by over one step: the applied sticks and the wind."""
    sticks: Sticks
    wind: Wind = Wind()


def helicopter_init(h0, phi0, params: Params) -> HelicopterState:
    """At rest at (h0, phi0), theta0 = theta_hover of `params`, dtheta0 = 0 (docs/model.md section 6)."""
    h0 = jnp.asarray(h0) + 0.0 * params.m_h
    z = 0.0 * h0
    return HelicopterState(h0, z, jnp.asarray(phi0) + z, z, params.theta_hover + z, z, z, z)


def rotor_thrust(theta0, params: Params):
    """Eq. 7, 2nd line: Gamma = k_nl (c^3/3 theta0 - c^2/2) [N]."""
    c = params.c_atm
    return params.k_nl * (c**3 / 3.0 * theta0 - c**2 / 2.0)


def trim_stick(params: Params):
    """The collective stick [rad] that holds a level hover: act_a0 theta_hover / act_b0
    (Eq. 7's actuator at rest at theta_hover, where Gamma = m_h g_h)."""
    return params.act_a0 * params.theta_hover / params.act_b0


def helicopter_dynamics(x: HelicopterState, u, params: Params) -> HelicopterState:
    """dx/dt: Eq. 7, the planar body, Eq. 9.

    `u` is a `HelicopterInput(sticks, wind)`, or the sticks alone (`Sticks` or any
    `(delta_coll, delta_roll)` pair) in still air. The wind (air-mass velocity [m/s], upward
    and +y) enters through the damping derivatives as z_w (v - w) and y_v (v_y - v)
    (Monte-Carlo gusts; still air in the model's model).
    """
    if isinstance(u, HelicopterInput):
        (d_coll, d_roll), (w_g, v_g) = u.sticks, u.wind
    else:
        (d_coll, d_roll), w_g, v_g = u, 0.0, 0.0
    gamma = rotor_thrust(x.theta0, params)
    c, s = jnp.cos(x.phi), jnp.sin(x.phi)
    return HelicopterState(
        h=x.v,
        v=gamma * c / params.m_h - params.g_h + params.z_w * (x.v - w_g),
        phi=x.p,
        p=-params.k13 * x.p + params.k12 * d_roll,
        theta0=x.dtheta0,
        dtheta0=-params.act_a1 * x.dtheta0 - params.act_a0 * x.theta0 + params.act_b0 * d_coll,
        y=x.v_y,
        v_y=gamma * s / params.m_h + params.y_v * (x.v_y - v_g),
    )


def helicopter_step(x: HelicopterState, u, params: Params, *, dt):
    """Scan body: RK4 over one step with the input held (`Sticks`, or a `HelicopterInput`
    with wind). Returns `(x_next, x)`.

    Use it to fly the helicopter on recorded sticks:
    `lax.scan(lambda x, u: helicopter_step(x, u, params, dt=0.01), x0, Sticks(coll, roll))`.
    """
    u = u if isinstance(u, HelicopterInput) else Sticks(*u)
    return rk4_step(helicopter_dynamics, x, u, params, dt), x


@component
class Helicopter:
    """The helicopter plant as a component (docs/model.md sections 3 and 6): `step(x_h,
    HelicopterInput, params) -> (x_next, x_h)` advances over one step `dt` [s], input held."""

    dt: float = static(0.01)

    def init(self, h0, phi0, params: Params) -> HelicopterState:
        return helicopter_init(h0, phi0, params)

    def step(self, x: HelicopterState, u, params: Params):
        return helicopter_step(x, u, params, dt=self.dt)


def transfer_functions(params: Params) -> dict:
    """Eq. 8 and 9 from the model linearised at hover, phi = 0 (docs/model.md section 3).

    height: Z_h/delta_coll = K4K5 / ((s^2 + K6 s + K7)(s^2 + K8 s + K9)),
            K4K5 = act_b0 z_theta, K6 = act_a1, K7 = act_a0, K8 = -z_w, K9 = 0 (Z_h as altitude)
    roll:   phi_h/delta_roll = K12 / (s (s + K13))
    pitch:  theta_h/delta_pitch = k14 / (s (s + k15))   (docs/model.md section 14)
    yaw:    psi_h/delta_yaw = k16 / (s (s + k17))       (section 14, at hover)
    Coefficients highest power first (scipy.signal convention) as JAX arrays, so the
    function works under jit and grad; `np.asarray` them for scipy. `params` must be unbatched
    (vmap the function for a batch).
    """
    k45 = jnp.asarray(params.act_b0 * params.z_theta, dtype=float)
    one = jnp.ones_like(k45)
    den_act = jnp.stack([one, params.act_a1 * one, params.act_a0 * one])
    den_body = jnp.stack([one, -params.z_w * one, 0.0 * one])
    return {
        "height": (k45[None], jnp.convolve(den_act, den_body)),
        "roll": (jnp.stack([params.k12 * one]), jnp.stack([one, params.k13 * one, 0.0 * one])),
        "pitch": (jnp.stack([params.k14 * one]), jnp.stack([one, params.k15 * one, 0.0 * one])),
        "yaw": (jnp.stack([params.k16 * one]), jnp.stack([one, params.k17 * one, 0.0 * one])),
    }
