"""The three-dimensional landing as a scenario type (docs/model.md section 14): the adapter
that gives the 3-D engine a `Trajectory3D`'s initial state, desired trajectory (held past its
own tf in a batch), default controller (the extended Eq. 6) and step count."""
from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp

from ..control.trajectory3d import HeldTrajectory3D, Trajectory3D
from ..core.params import Params
from ..engine.scenario import ScenarioParts, register_scenario
from ..plants.spacecraft3d import TrajectoryController3D, spacecraft3d_at_rest
from .landing import Ranges

__all__ = ["Landing3DType", "Ranges3D"]


@dataclasses.dataclass(frozen=True)
class Ranges3D(Ranges):
    """`Ranges` of a 3-D landing (docs/model.md section 14): z0 [m], phi0 [rad], tf [s], amax
    [m/s^2] as the planar ones, and pitch0 [rad] (default +-pi/5, as roll)."""
    pitch0: tuple = (-math.pi / 5, math.pi / 5)

    def check(self):
        super().check()
        v = self.pitch0
        if not (isinstance(v, tuple) and len(v) == 2 and math.isfinite(v[0])
                and math.isfinite(v[1]) and v[0] <= v[1]):
            raise ValueError(f"pitch0 range must be a finite pair lo <= hi, got {v!r}")
        return self


class Landing3DType:
    """Adapter of `Trajectory3D`: both crafts at rest at x = y = 0, h = -z0, roll phi0, pitch
    pitch0, yaw 0 (section 14)."""
    required_reference = None
    dims = 3

    def parts(self, traj: Trajectory3D, params: Params, dt: float) -> ScenarioParts:
        desired = HeldTrajectory3D.for_steps(traj, dt)
        x_s0 = spacecraft3d_at_rest(-jnp.asarray(traj.z0), traj.phi0, traj.pitch0, params)
        return ScenarioParts(x_s0, desired, TrajectoryController3D(desired),
                             jnp.round(traj.tf / dt))

    def landing(self, traj, x_s_final):
        return None


register_scenario(Trajectory3D, Landing3DType())
