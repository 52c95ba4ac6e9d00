"""Three-dimensional helicopter plant flown on all four sticks (docs/model.md section 14).

State `HelicopterState3D(x, y, z, vx, vy, vz, phi, theta, psi, p, q, r, theta0, dtheta0)`:
inertial NED position [m] and velocity [m/s], Z-Y-X Euler angles [rad], body rates [rad/s], and
the collective blade pitch [rad] with its rate [rad/s]. Inputs: sticks `(delta_coll,
delta_roll, delta_pitch, delta_yaw)` [rad of blade-pitch command]. The collective actuator and
the rotor thrust `Gamma` are section 3's (`jaxemu.plants.helicopter.rotor_thrust`):

    d2theta0/dt2 + act_a1 dtheta0/dt + act_a0 theta0 = act_b0 delta_coll
    dv/dt = -(Gamma/m_h) b3 + g_h e3 + diag(x_u, y_v, z_w) (v - wind)
    dp/dt = -k13 p + k12 delta_roll
    dq/dt = -k15 q + k14 delta_pitch
    dr/dt = -k17 r + k16 delta_yaw + k_qz (Gamma - m_h g_h)     [decision: main-rotor torque reaction]
    Euler-angle rates from (p, q, r) as `kinematics.euler_rates`.

With `k_qz = 0`, started in the plane (x = theta = psi = 0, at rest in those channels) and flown
with delta_pitch = delta_yaw = 0, it stays in the plane and equals section 3's helicopter bit for
bit (h = -z, v = -vz, v_y = vy; tested). Linearised at hover, `theta/delta_pitch = k14/(s (s +
k15))` and `psi/delta_yaw = k16/(s (s + k17))` (`transfer_functions`' "pitch" and "yaw").
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from ..core.components import component, static
from ..core.integrate import rk4_step
from ..core.params import Params
from .helicopter import rotor_thrust
from .kinematics import euler_rates, thrust_axis

__all__ = ["HelicopterState3D", "Sticks3D", "Wind3D", "HelicopterInput3D",
           "helicopter3d_dynamics", "helicopter3d_init", "helicopter3d_step", "Helicopter3D"]


class HelicopterState3D(NamedTuple):
    """The helicopter's 14 states (docs/model.md section 14), inertial NED position/velocity."""
    x: Any        # north position [m]
    y: Any        # east position [m]
    z: Any        # down position [m] (= -altitude h)
    vx: Any       # north velocity [m/s]
    vy: Any       # east velocity [m/s]
    vz: Any       # down velocity [m/s] (= -climb rate)
    phi: Any      # roll [rad] (Z-Y-X Euler angle; positive right side down)
    theta: Any    # pitch [rad] (positive nose up)
    psi: Any      # yaw [rad]
    p: Any        # body roll rate [rad/s]
    q: Any        # body pitch rate [rad/s]
    r: Any        # body yaw rate [rad/s]
    theta0: Any   # collective blade pitch [rad]
    dtheta0: Any  # its rate [rad/s]


class Sticks3D(NamedTuple):
    coll: Any    # collective stick delta_coll [rad]
    roll: Any    # lateral cyclic delta_roll [rad]
    pitch: Any   # longitudinal cyclic delta_pitch [rad]
    yaw: Any     # tail-rotor (pedal) stick delta_yaw [rad]


class Wind3D(NamedTuple):
    """Air-mass velocity at the helicopter, inertial NED [m/s] (gusts; 0 in still air)."""
    x: Any = 0.0   # toward north
    y: Any = 0.0   # toward east
    z: Any = 0.0   # downward


class HelicopterInput3D(NamedTuple):
    """What the helicopter is driven by over one step: the applied sticks and the wind."""
    sticks: Sticks3D
    wind: Wind3D = Wind3D()


def helicopter3d_init(h0, phi0, pitch0, params: Params, x0=0.0, y0=0.0,
                      psi0=0.0) -> HelicopterState3D:
    """At rest at altitude h0 [m] (z = -h0), roll phi0, pitch pitch0, yaw psi0 [rad], at
    (x0, y0) [m]; theta0 = theta_hover of `params`, dtheta0 = 0 (docs/model.md section 14)."""
    h0 = jnp.asarray(h0) + 0.0 * params.m_h
    o = 0.0 * h0
    return HelicopterState3D(jnp.asarray(x0) + o, jnp.asarray(y0) + o, -h0, o, o, o,
                             jnp.asarray(phi0) + o, jnp.asarray(pitch0) + o,
                             jnp.asarray(psi0) + o, o, o, o, params.theta_hover + o, o)


def helicopter3d_dynamics(x: HelicopterState3D, u, params: Params) -> HelicopterState3D:
    """dx/dt of section 14's helicopter.

    `u` is a `HelicopterInput3D(sticks, wind)`, or the sticks alone (`Sticks3D` or any
    `(delta_coll, delta_roll, delta_pitch, delta_yaw)`) in still air. The wind (inertial NED
    air-mass velocity [m/s]) enters through the damping derivatives, diag(x_u, y_v, z_w)
    (v - wind), as in the planar helicopter.
    """
    if isinstance(u, HelicopterInput3D):
        (d_coll, d_roll, d_pitch, d_yaw), (wx, wy, wz) = u.sticks, u.wind
    else:
        (d_coll, d_roll, d_pitch, d_yaw), wx, wy, wz = u, 0.0, 0.0, 0.0
    gamma = rotor_thrust(x.theta0, params)
    bx, by, bz = thrust_axis(x.phi, x.theta, x.psi)
    dphi, dtheta, dpsi = euler_rates(x.phi, x.theta, x.p, x.q, x.r)
    m = params.m_h
    # -(Gamma b3)/m_h written as section 3's `gamma * c / m_h`, so the plane is bit-exact.
    return HelicopterState3D(
        x=x.vx, y=x.vy, z=x.vz,
        vx=-(gamma * bx / m) + params.x_u * (x.vx - wx),
        vy=-(gamma * by / m) + params.y_v * (x.vy - wy),
        vz=-(gamma * bz / m) + params.g_h + params.z_w * (x.vz - wz),
        phi=dphi, theta=dtheta, psi=dpsi,
        p=-params.k13 * x.p + params.k12 * d_roll,
        q=-params.k15 * x.q + params.k14 * d_pitch,
        r=-params.k17 * x.r + params.k16 * d_yaw + params.k_qz * (gamma - m * params.g_h),
        theta0=x.dtheta0,
        dtheta0=-params.act_a1 * x.dtheta0 - params.act_a0 * x.theta0 + params.act_b0 * d_coll,
    )


def helicopter3d_step(x: HelicopterState3D, u, params: Params, *, dt):
    """Scan body: RK4 over one step (docs/model.md section 6) with the input held (`Sticks3D`
    or any 4-sequence, or a `HelicopterInput3D` with wind). Returns `(x_next, x)`."""
    u = u if isinstance(u, HelicopterInput3D) else Sticks3D(*u)
    return rk4_step(helicopter3d_dynamics, x, u, params, dt), x


@component
class Helicopter3D:
    """The three-dimensional helicopter as a component (docs/model.md sections 14 and 6):
    `step(x_h, HelicopterInput3D or Sticks3D, params) -> (x_next, x_h)` advances over one step
    `dt` [s], input held."""

    dt: float = static(0.01)

    def init(self, h0, phi0, pitch0, params: Params, x0=0.0, y0=0.0) -> HelicopterState3D:
        return helicopter3d_init(h0, phi0, pitch0, params, x0, y0)

    def step(self, x: HelicopterState3D, u, params: Params):
        return helicopter3d_step(x, u, params, dt=self.dt)
