"""The three-dimensional landing as a scenario type (docs/model.md section 14): the adapter
that gives the 3-D engine a `Trajectory3D`'s initial state, desired trajectory (held past its
own tf in a batch), default controller (the extended Eq. 6) and step count; the ranges of 3-D
landings (`Ranges3D`) and Monte-Carlo's 3-D scenario distribution (`ScenarioDist3D`, its
draws on their own sub-stream `SPREAD_3D_STREAM`: `sample_extras_3d`)."""
from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ..core.components import register_pytree_dataclass
from ..control.trajectory3d import HeldTrajectory3D, Trajectory3D
from ..core.params import Params
from ..engine.scenario import ScenarioParts, register_scenario
from ..plants.spacecraft3d import TrajectoryController3D, spacecraft3d_at_rest
from .landing import Ranges, ScenarioDist, perturbed_params

__all__ = ["Landing3DType", "Ranges3D", "ScenarioDist3D", "UNCERTAIN_3D", "SPREAD_3D_STREAM",
           "Extras3D", "sample_extras_3d", "perturbed_params_3d", "perturbed_plant_3d"]


@dataclasses.dataclass(frozen=True)
class Ranges3D(Ranges):
    """`Ranges` of a 3-D landing (docs/model.md section 14): z0 [m], phi0 [rad], tf [s], amax
    [m/s^2] as the planar ones, and pitch0 [rad] (default +-pi/5, as roll)."""
    pitch0: tuple = (-math.pi / 5, math.pi / 5)

    def check(self):
        super().check()
        _check_pitch0(self.pitch0)
        return self


def _check_pitch0(v, where: str = ""):
    if not (isinstance(v, tuple) and len(v) == 2 and math.isfinite(v[0])
            and math.isfinite(v[1]) and v[0] <= v[1]):
        raise ValueError(f"{where}pitch0 range must be a finite pair lo <= hi, got {v!r}")


#: The 3-D helicopter's constants (docs/model.md section 14) perturbed by a 3-D Monte-Carlo, as
#: relative uniform spreads, beside the planar `UNCERTAIN`.
UNCERTAIN_3D = ("k14", "k15", "k16", "k17", "k_qz", "x_u")

#: The sub-stream of a 3-D scenario's extras (pitch0 and the UNCERTAIN_3D scales): scenario i
#: draws them from fold_in(its key, SPREAD_3D_STREAM), its key being `sample_scenarios`'; its
#: planar draws are `sample_scenarios`' unchanged.
SPREAD_3D_STREAM = 0x33445350


@dataclasses.dataclass(frozen=True)
class ScenarioDist3D(ScenarioDist):
    """Monte-Carlo's distribution of 3-D landings (docs/model.md section 14): every field of
    `ScenarioDist` with its meaning there (z0, phi0, tf, amax; the planar spreads c_atm, m_h,
    z_w, k12, k13, act_a0; dh0, dphi0; gusts and noise), and

    pitch0 [rad]: the initial pitch range, uniform (default +-pi/5, as roll).
    k14 [-]: relative spread of the pitch-cyclic effectiveness k14 [1/s^2 per rad];
    k15 [-]: of the pitch damping k15 [1/s];
    k16 [-]: of the tail-rotor (yaw) effectiveness k16 [1/s^2 per rad];
    k17 [-]: of the yaw damping k17 [1/s];
    k_qz [-]: of the main-rotor torque reaction on yaw k_qz [rad/s^2 per N];
    x_u [-]: of the longitudinal drag derivative x_u [1/s];
    each as the planar ones: p = p_nominal (1 + s U(-1, 1)). Defaults: 0.10 on the cyclic and
    pedal channels (k14 .. k17, as k12 and k13: effectiveness and damping of a rate loop,
    identified to about 10 %), 0.20 on k_qz and x_u (as z_w: a torque reaction and a drag
    derivative, the least known of the model helicopter's constants).

    The gusts are the planar `GustsAndNoise` (vertical and lateral; the north gust is 0) and
    the noise is on the helicopter's altitude and roll (`jaxemu.plants.pair3d`).
    """
    pitch0: tuple = (-math.pi / 5, math.pi / 5)
    k14: float = 0.10
    k15: float = 0.10
    k16: float = 0.10
    k17: float = 0.10
    k_qz: float = 0.20
    x_u: float = 0.20

    def check(self):
        """`ScenarioDist.check`, the pitch0 range (finite, lo <= hi, inside +-pi/2: the
        failure bound), and the 3-D spreads: finite, >= 0 and < 1 (every drawn constant
        keeps its nominal sign)."""
        ScenarioDist.check(self)
        _check_pitch0(self.pitch0, "dist.")
        if not (-math.pi / 2 < self.pitch0[0] and self.pitch0[1] < math.pi / 2):
            raise ValueError(f"dist.pitch0 range must lie inside (-pi/2, pi/2) (the failure "
                             f"bound of pitch), got {self.pitch0}")
        for name in UNCERTAIN_3D:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not (
                    math.isfinite(v) and v >= 0):
                raise ValueError(f"dist.{name} must be a finite spread >= 0, got {v!r}")
            if v >= 1:
                raise ValueError(f"dist.{name} = {v} would allow a {name} of the opposite sign "
                                 f"or zero: relative spreads of the 3-D constants must be < 1")
        return self

    @classmethod
    def from_planar(cls, dist: ScenarioDist, **kw) -> "ScenarioDist3D":
        """A planar `ScenarioDist`'s fields with the 3-D defaults (or `kw`) for the rest."""
        planar = {f.name: getattr(dist, f.name) for f in dataclasses.fields(ScenarioDist)}
        return cls(**{**planar, **kw}).check()


register_pytree_dataclass(ScenarioDist3D)        # every field a leaf


class Extras3D(NamedTuple):
    """A 3-D scenario's draws beyond the planar `Scenario`."""
    pitch0: Any      # [rad]
    scale: Any       # (len(UNCERTAIN_3D),) multipliers of the 3-D constants


def sample_extras_3d(scenarios, dist: ScenarioDist3D) -> Extras3D:
    """The extras of a batch of planar `Scenario`s (`sample_scenarios`), each from
    fold_in(its key, SPREAD_3D_STREAM) alone (traceable)."""
    def one(key):
        dt = jnp.result_type(float)
        u = jax.random.uniform(jax.random.fold_in(key, SPREAD_3D_STREAM),
                               (1 + len(UNCERTAIN_3D),), dt)
        pitch0 = dist.pitch0[0] + (dist.pitch0[1] - dist.pitch0[0]) * u[0]
        spreads = jnp.asarray([getattr(dist, n) for n in UNCERTAIN_3D], dt)
        return Extras3D(pitch0, 1.0 + spreads * (2.0 * u[1:] - 1.0))
    return jax.vmap(one)(scenarios.key)


def perturbed_params_3d(params: Params, scale) -> Params:
    """`params` with each UNCERTAIN_3D constant multiplied by `scale[i]` (traceable)."""
    return dataclasses.replace(params, **{n: getattr(params, n) * scale[i]
                                          for i, n in enumerate(UNCERTAIN_3D)})


def perturbed_plant_3d(params: Params, scale, scale_3d) -> Params:
    """A 3-D scenario's helicopter: the planar UNCERTAIN constants scaled by `scale` (its
    `Scenario.scale`), then the UNCERTAIN_3D ones by `scale_3d` (its `Extras3D.scale`)."""
    return perturbed_params_3d(perturbed_params(params, scale), scale_3d)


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
