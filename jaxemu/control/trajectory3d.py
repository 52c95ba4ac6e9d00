"""Desired three-dimensional landing trajectories (docs/model.md section 14).

Height: the cubic of Eq. 1 (section 4); roll: the line of Eq. 2, `phi0 -> phif`; pitch: the same
line `pitch0 -> pitchf` (named so apart from the collective's `theta0`); yaw 0. The height
polynomial and the lines are those of `jaxemu.control.trajectory.Trajectory`, reused, so a
`Trajectory3D` with zero pitch has exactly the planar trajectory's height and roll.
"""
from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.components import register_pytree_dataclass
from ..core.params import is_concrete
from .trajectory import HeightSample, HeldTrajectory, RollSample, Trajectory

__all__ = ["Trajectory3D", "HeldTrajectory3D", "landing_trajectory_3d", "PitchSample",
           "YawSample", "paper_trial_3d", "TRIALS_3D"]


class PitchSample(NamedTuple):
    """Desired pitch theta_d and its first two time derivatives (rad, rad/s, rad/s^2)."""
    theta: Any
    dtheta: Any
    d2theta: Any


class YawSample(NamedTuple):
    """Desired yaw psi_d and its first two time derivatives (rad, rad/s, rad/s^2): zero."""
    psi: Any
    dpsi: Any
    d2psi: Any


@register_pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Trajectory3D:
    """A three-dimensional landing trajectory (docs/model.md section 14). Fields may be scalars
    or equally shaped arrays.

    z0, zf [m]: initial and final z (positive down); phi0, phif [rad]: initial and final roll;
    pitch0, pitchf [rad]: initial and final pitch; tf [s]: duration. Zero vertical velocity at
    both ends (Eq. 1), roll and pitch linear in time (Eq. 2), yaw 0. Both crafts start at rest
    at x = y = 0 (section 14).
    """

    z0: Any
    phi0: Any
    pitch0: Any
    tf: Any
    zf: Any = 0.0
    phif: Any = 0.0
    pitchf: Any = 0.0

    @property
    def shape(self):
        return jnp.broadcast_shapes(*(jnp.shape(x) for x in jax.tree_util.tree_leaves(self)))

    def planar(self) -> Trajectory:
        """The planar `Trajectory` of the same height and roll (section 4)."""
        return Trajectory(self.z0, self.phi0, self.tf, self.zf, self.phif)

    def z(self, t):
        """Desired z(t) [m], Eq. 1 (positive down)."""
        return self.planar().z(t)

    def height(self, t) -> HeightSample:
        """Desired altitude h_d(t) = -z(t) and its derivatives (Eq. 1, section 4)."""
        return self.planar().height(t)

    def roll(self, t) -> RollSample:
        """Desired roll phi_d(t) and its derivatives (Eq. 2)."""
        return self.planar().roll(t)

    def pitch(self, t) -> PitchSample:
        """Desired pitch theta_d(t) and its derivatives: Eq. 2's line from pitch0 to pitchf."""
        s = Trajectory(self.z0, self.pitch0, self.tf, self.zf, self.pitchf).roll(t)
        return PitchSample(*s)

    def yaw(self, t) -> YawSample:
        """Desired yaw: 0 (section 14)."""
        z = 0.0 * self.roll(t).phi
        return YawSample(z, z, z)


@register_pytree_dataclass
@dataclasses.dataclass(frozen=True)
class HeldTrajectory3D:
    """A `Trajectory3D` held at its end after `t_hold` [s] (as the planar `HeldTrajectory`:
    the padded steps past a trajectory's own round(tf/dt) steps in a batch of different tf)."""

    traj: Trajectory3D
    t_hold: Any

    @property
    def zf(self):
        return self.traj.zf

    def _held(self, angle0, anglef) -> HeldTrajectory:
        t = self.traj
        return HeldTrajectory(Trajectory(t.z0, angle0, t.tf, t.zf, anglef), self.t_hold)

    def height(self, t) -> HeightSample:
        return self._held(self.traj.phi0, self.traj.phif).height(t)

    def roll(self, t) -> RollSample:
        return self._held(self.traj.phi0, self.traj.phif).roll(t)

    def pitch(self, t) -> PitchSample:
        return PitchSample(*self._held(self.traj.pitch0, self.traj.pitchf).roll(t))

    def yaw(self, t) -> YawSample:
        z = 0.0 * self.roll(t).phi
        return YawSample(z, z, z)

    @classmethod
    def for_steps(cls, traj: Trajectory3D, dt: float) -> "HeldTrajectory3D":
        """Held after its own round(tf/dt) steps (half a step later, so t_n itself is not)."""
        return cls(traj, (jnp.round(traj.tf / dt) + 0.5) * dt)


def landing_trajectory_3d(z0, phi0, pitch0, tf, zf=0.0, phif=0.0, pitchf=0.0) -> Trajectory3D:
    """Build a `Trajectory3D` (docs/model.md section 14); arguments broadcast together.

    Scalars give a scalar trajectory; arrays broadcast to one batch shape. Raises ValueError
    when shapes do not broadcast, a concrete value is not finite, or `tf <= 0`; TypeError for a
    non-numeric argument (as `landing_trajectory`).
    """
    args = dict(z0=z0, phi0=phi0, pitch0=pitch0, tf=tf, zf=zf, phif=phif, pitchf=pitchf)
    shapes = {}
    for k, v in args.items():
        if isinstance(v, (str, bytes)) or v is None:
            raise TypeError(f"landing_trajectory_3d: {k} must be a number or array, got {v!r}")
        shapes[k] = jnp.shape(v)
    try:
        shape = np.broadcast_shapes(*shapes.values())
    except ValueError:
        raise ValueError(
            "landing_trajectory_3d: argument shapes do not broadcast: "
            + ", ".join(f"{k}{tuple(s)}" for k, s in shapes.items())) from None
    for k, v in args.items():
        if is_concrete(v):
            a = np.asarray(v, dtype=float)
            if not np.all(np.isfinite(a)):
                raise ValueError(f"landing_trajectory_3d: {k} must be finite, got {v!r}")
            if k == "tf" and np.any(a <= 0):
                raise ValueError(f"landing_trajectory_3d: tf must be > 0 s, got {v!r}")
    if shape == ():
        return Trajectory3D(**args)
    return Trajectory3D(**{k: jnp.broadcast_to(jnp.asarray(v, dtype=jnp.result_type(float)),
                                               shape) for k, v in args.items()})


#: The paper's two trials carried into 3-D (the project's choice, docs/3d.md): each trial's
#: height and roll (TRIAL_1, TRIAL_2), with the nose pitched down by half the roll.
TRIALS_3D = {1: (-150.0, float(np.pi / 10), float(-np.pi / 20), 10.0),
             2: (-75.0, float(np.pi / 5), float(-np.pi / 10), 10.0)}


def paper_trial_3d(i: int) -> Trajectory3D:
    """Trial 1 or 2 in 3-D: (z0, phi0, pitch0, tf) of `TRIALS_3D`."""
    if i not in TRIALS_3D:
        raise ValueError(f"paper_trial_3d: trial must be 1 or 2, got {i!r}")
    return landing_trajectory_3d(*TRIALS_3D[i])
