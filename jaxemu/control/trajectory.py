"""Desired landing trajectories: the cubic height of Eq. 1 and the linear roll of Eq. 2.

`z` is the paper's NED-style coordinate (positive down, `z = -altitude`); the plants work in
altitude `h = -z`. All derivatives are analytic.
"""
from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.components import register_pytree_dataclass
from ..core.params import is_concrete

__all__ = ["Trajectory", "landing_trajectory", "HeightSample", "RollSample", "HeldTrajectory",
           "TRIAL_1", "TRIAL_2", "paper_trial"]


class HeightSample(NamedTuple):
    """Desired altitude h_d = -z_d and its first four time derivatives (m, m/s, ... m/s^4)."""
    h: Any
    dh: Any
    d2h: Any
    d3h: Any
    d4h: Any


class RollSample(NamedTuple):
    """Desired roll phi_d and its first two time derivatives (rad, rad/s, rad/s^2)."""
    phi: Any
    dphi: Any
    d2phi: Any


@register_pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A landing trajectory (Eq. 1, 2). Fields may be scalars or equally shaped arrays.

    z0, zf [m]: initial and final z (positive down); phi0, phif [rad]: initial and final roll;
    tf [s]: duration. Zero vertical velocity at both ends (Eq. 1's conditions).
    """

    z0: Any
    phi0: Any
    tf: Any
    zf: Any = 0.0
    phif: Any = 0.0

    @property
    def shape(self):
        return jnp.broadcast_shapes(*(jnp.shape(x) for x in jax.tree_util.tree_leaves(self)))

    def coefficients(self):
        """(a0, a1, a2, a3, b0, b1) of Eq. 1 and Eq. 2."""
        dz = self.zf - self.z0
        a2 = 3.0 * dz / self.tf**2
        a3 = -2.0 * dz / self.tf**3
        b1 = (self.phif - self.phi0) / self.tf
        return self.z0, 0.0 * dz, a2, a3, self.phi0, b1

    def z(self, t):
        """Desired z(t) [m], Eq. 1 (positive down)."""
        return -self.height(t).h

    def height(self, t) -> HeightSample:
        """Desired altitude h_d(t) = -z(t) and its derivatives, Eq. 1 differentiated."""
        a0, _, a2, a3, _, _ = self.coefficients()
        z = a0 + a2 * t**2 + a3 * t**3
        dz = 2 * a2 * t + 3 * a3 * t**2
        d2z = 2 * a2 + 6 * a3 * t
        d3z = 6 * a3 + 0.0 * t
        return HeightSample(-z, -dz, -d2z, -d3z, 0.0 * z)

    def roll(self, t) -> RollSample:
        """Desired roll phi_d(t) and its derivatives, Eq. 2."""
        _, _, _, _, b0, b1 = self.coefficients()
        phi = b0 + b1 * t
        return RollSample(phi, b1 + 0.0 * t, 0.0 * phi)


@register_pytree_dataclass
@dataclasses.dataclass(frozen=True)
class HeldTrajectory:
    """A `Trajectory` held at its end after `t_hold` [s] (the padded steps past a trajectory's
    own n = round(tf/dt) steps in a batch of different tf; never inside its own [0, tf])."""

    traj: Trajectory
    t_hold: Any

    @property
    def zf(self):
        return self.traj.zf

    def height(self, t) -> HeightSample:
        s = self.traj.height(t)
        hf = -self.traj.zf + 0.0 * s.h
        hold = HeightSample(hf, 0.0 * s.h, 0.0 * s.h, 0.0 * s.h, 0.0 * s.h)
        return HeightSample(*(jnp.where(t > self.t_hold, b, a) for a, b in zip(s, hold)))

    def roll(self, t) -> RollSample:
        s = self.traj.roll(t)
        hold = RollSample(self.traj.phif + 0.0 * s.phi, 0.0 * s.phi, 0.0 * s.phi)
        return RollSample(*(jnp.where(t > self.t_hold, b, a) for a, b in zip(s, hold)))

    @classmethod
    def for_steps(cls, traj: Trajectory, dt: float) -> "HeldTrajectory":
        """Held after its own round(tf/dt) steps (half a step later, so t_n itself is not)."""
        return cls(traj, (jnp.round(traj.tf / dt) + 0.5) * dt)


def landing_trajectory(z0, phi0, tf, zf=0.0, phif=0.0) -> Trajectory:
    """Build a `Trajectory` from Eq. 1/2 boundary values; arguments broadcast together.

    Scalars give a scalar trajectory; arrays broadcast to one batch shape (e.g. a grid of
    initial heights). Raises ValueError when shapes do not broadcast, a concrete value is not
    finite, or `tf <= 0`; TypeError for a non-numeric argument.
    """
    args = dict(z0=z0, phi0=phi0, tf=tf, zf=zf, phif=phif)
    shapes = {}
    for k, v in args.items():
        if isinstance(v, (str, bytes)) or v is None:
            raise TypeError(f"landing_trajectory: {k} must be a number or array, got {v!r}")
        shapes[k] = jnp.shape(v)
    try:
        shape = np.broadcast_shapes(*shapes.values())
    except ValueError:
        raise ValueError(
            "landing_trajectory: argument shapes do not broadcast: "
            + ", ".join(f"{k}{tuple(s)}" for k, s in shapes.items())) from None
    for k, v in args.items():
        if is_concrete(v):
            a = np.asarray(v, dtype=float)
            if not np.all(np.isfinite(a)):
                raise ValueError(f"landing_trajectory: {k} must be finite, got {v!r}")
            if k == "tf" and np.any(a <= 0):
                raise ValueError(f"landing_trajectory: tf must be > 0 s, got {v!r}")
    if shape == ():
        return Trajectory(**args)
    return Trajectory(**{k: jnp.broadcast_to(jnp.asarray(v, dtype=jnp.result_type(float)), shape)
                         for k, v in args.items()})


#: Paper trial 1 (Eq. 13, 14) and trial 2 (Eq. 17) as (z0, phi0, tf).
TRIAL_1 = (-150.0, float(np.pi / 10), 10.0)
TRIAL_2 = (-75.0, float(np.pi / 5), 10.0)


def paper_trial(i: int) -> Trajectory:
    """Trajectory of the paper's trial 1 (Eq. 13, 14) or trial 2 (Eq. 17)."""
    if i not in (1, 2):
        raise ValueError(f"paper_trial: trial must be 1 or 2, got {i!r}")
    return landing_trajectory(*(TRIAL_1 if i == 1 else TRIAL_2))
