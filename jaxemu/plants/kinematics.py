"""Attitude kinematics of the three-dimensional plants (docs/model.md section 14).

Inertial frame north-east-down (`x` forward, `y` right, `z` down), body frame
forward-right-down, attitude by Z-Y-X Euler angles: yaw `psi`, pitch `theta`, roll `phi` [rad].
The rotation from body to inertial coordinates is

    R = Rz(psi) Ry(theta) Rx(phi)

and its third column `b3` is the body's down axis in inertial coordinates: a thrust `T` along
the body's upward axis is the inertial force `-T b3` (positive roll tilts it toward `+y`,
positive pitch, nose up, toward `-x`). Body rates `(p, q, r)` [rad/s] give the Euler-angle rates

    dphi/dt   = p + (q sin phi + r cos phi) tan theta
    dtheta/dt = q cos phi - r sin phi
    dpsi/dt   = (q sin phi + r cos phi) / cos theta

(singular at theta = +-pi/2; angles are not wrapped). Every function works element-wise on
scalars or equally shaped arrays, under jit, vmap and grad.
"""
from __future__ import annotations

import jax.numpy as jnp

__all__ = ["rotation_matrix", "thrust_axis", "euler_rates"]


def rotation_matrix(phi, theta, psi):
    """R = Rz(psi) Ry(theta) Rx(phi), body to inertial (docs/model.md section 14).

    Returns an array of shape `broadcast(phi, theta, psi).shape + (3, 3)`; `R[..., i, j]` is
    inertial component i of body axis j.
    """
    cf, sf = jnp.cos(phi), jnp.sin(phi)
    ct, st = jnp.cos(theta), jnp.sin(theta)
    cp, sp = jnp.cos(psi), jnp.sin(psi)
    rows = [
        [cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
        [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
        [-st, ct * sf, ct * cf],
    ]
    shape = jnp.broadcast_shapes(jnp.shape(phi), jnp.shape(theta), jnp.shape(psi))
    return jnp.stack([jnp.stack([jnp.broadcast_to(e, shape) for e in row], -1) for row in rows],
                     -2)


def thrust_axis(phi, theta, psi):
    """b3, the third column of R (the body's down axis in inertial NED coordinates):

        b3 = (cos psi sin theta cos phi + sin psi sin phi,
              sin psi sin theta cos phi - cos psi sin phi,
              cos theta cos phi)

    as a tuple of three arrays (so a state's batch shape is kept). A thrust T along the body's
    upward axis is the inertial force -T b3.
    """
    cf, sf = jnp.cos(phi), jnp.sin(phi)
    ct, st = jnp.cos(theta), jnp.sin(theta)
    cp, sp = jnp.cos(psi), jnp.sin(psi)
    return (cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf)


def euler_rates(phi, theta, p, q, r):
    """Z-Y-X Euler-angle rates (dphi/dt, dtheta/dt, dpsi/dt) [rad/s] from body rates (p, q, r)
    [rad/s] at roll `phi` and pitch `theta` (docs/model.md section 14; yaw does not enter)."""
    sf, cf = jnp.sin(phi), jnp.cos(phi)
    st, ct = jnp.sin(theta), jnp.cos(theta)
    a = q * sf + r * cf
    # tan(theta) as sin/cos: the thrust axis needs both anyway (one transcendental less a step)
    b = a / ct
    return p + b * st, q * cf - r * sf, b
