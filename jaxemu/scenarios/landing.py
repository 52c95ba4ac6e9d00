"""Landing scenarios: the ranges of the trajectories (one dataclass for training batches and
Monte-Carlo), the feasibility rule (one function), and Monte-Carlo's scenario distribution.

A cubic descent of |z0| metres in tf seconds needs a peak acceleration of 6 |z0| / tf^2 (Eq. 1
at t = 0 and t = tf); a trajectory is feasible when that is at most `amax`.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.components import register_pytree_dataclass
from ..control.controller import TrajectoryController
from ..control.trajectory import HeldTrajectory, Trajectory
from ..core.params import Params
from ..engine.scenario import ScenarioParts, register_scenario
from ..plants.spacecraft import spacecraft_at_rest

__all__ = ["Ranges", "feasible", "z0_floor", "ScenarioDist", "mars_dist", "Scenario",
           "sample_scenarios", "perturbed_params", "UNCERTAIN", "DriftRanges"]

#: Plant constants perturbed by Monte-Carlo, as relative uniform spreads.
UNCERTAIN = ("c_atm", "m_h", "z_w", "k12", "k13", "act_a0")


def feasible(z0, tf, amax):
    """6 |z0| / tf^2 <= amax (NumPy or JAX arrays; a hair of slack for rounding)."""
    xp = jnp if any(isinstance(v, jax.Array) for v in (z0, tf, amax)) else np
    return 6.0 * xp.abs(xp.asarray(z0)) / xp.asarray(tf) ** 2 <= amax + 1e-12


def z0_floor(tf, amax):
    """The lowest feasible z0 [m] for a duration tf: -amax tf^2 / 6."""
    return -amax * tf**2 / 6.0


def _plain(*values) -> bool:
    """True when every value is a Python or NumPy real number (not a tracer or a sentinel),
    so the dataclass can be validated (JAX rebuilds pytrees with tracers)."""
    flat = []
    for v in values:
        flat.extend(v if isinstance(v, tuple) else (v,))
    return all(isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool)
               for v in flat)


@dataclasses.dataclass(frozen=True)
class Ranges:
    """Closed ranges [lo, hi] of z0 [m] (positive down, so negative), phi0 [rad], tf [s], and
    the largest allowed peak acceleration amax [m/s^2] (`feasible`)."""
    z0: tuple = (-300.0, -30.0)
    phi0: tuple = (-math.pi / 5, math.pi / 5)
    tf: tuple = (8.0, 20.0)
    amax: float = 12.0

    def __post_init__(self):
        if _plain(self.z0, self.phi0, self.tf, self.amax):
            self.check()

    def check(self):
        """ValueError naming the range that is not a finite lo <= hi."""
        for name in ("z0", "phi0", "tf"):
            v = getattr(self, name)
            if not (isinstance(v, tuple) and len(v) == 2):
                raise ValueError(f"{name} range must be a pair (lo, hi), got {v!r}")
            lo, hi = v
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                raise ValueError(f"{name} range must be finite with lo <= hi, got {(lo, hi)}")
        if self.tf[0] <= 0:
            raise ValueError(f"tf range must be > 0 s, got {self.tf}")
        if self.z0[1] >= 0:
            raise ValueError(f"z0 range must be < 0 m (z0 is positive down: above the ground "
                             f"is negative), got {self.z0}")
        if not (math.isfinite(self.amax) and self.amax > 0):
            raise ValueError(f"amax must be > 0 m/s^2, got {self.amax}")
        if not feasible(self.z0[1], self.tf[1], self.amax):
            raise ValueError(f"no feasible landing in the ranges: even z0 = {self.z0[1]} m in "
                             f"tf = {self.tf[1]} s needs 6|z0|/tf^2 = "
                             f"{6 * abs(self.z0[1]) / self.tf[1] ** 2:.4g} m/s^2 > amax = "
                             f"{self.amax}")
        return self

    @property
    def ranges(self) -> "Ranges":
        """The trajectory ranges alone (also of a `ScenarioDist`)."""
        return Ranges(tuple(self.z0), tuple(self.phi0), tuple(self.tf), float(self.amax))

    def to_dict(self) -> dict:
        return {f.name: (list(v) if isinstance(v, tuple) else float(v))
                for f in dataclasses.fields(self) for v in [getattr(self, f.name)]}

    @classmethod
    def from_dict(cls, d: dict):
        return cls(**{k: (tuple(float(x) for x in v) if isinstance(v, list) else float(v))
                      for k, v in d.items()})

    def replace(self, **kw):
        return dataclasses.replace(self, **kw)


@dataclasses.dataclass(frozen=True)
class ScenarioDist(Ranges):
    """Monte-Carlo's scenario distribution: the `Ranges` of the trajectories (z0 uniform on
    the feasible part of its range given tf) and, uniform unless stated:

    c_atm, m_h, z_w, k12, k13, act_a0 [-]: relative spreads: p = p_nominal (1 + s U(-1, 1)).
    dh0 [m], dphi0 [rad]: initial helicopter offset, uniform in [-x, x].
    gust_tau [s], gust_w, gust_v [m/s]: first-order Gauss-Markov gusts (vertical, lateral) with
      time constant tau and stationary standard deviations; they start from their stationary
      distribution. noise_h [m], noise_phi [rad]: standard deviations of white Gaussian sensor
      noise on the helicopter altitude and roll read by the `feedback` law.
    """
    c_atm: float = 0.03
    m_h: float = 0.10
    z_w: float = 0.20
    k12: float = 0.10
    k13: float = 0.10
    act_a0: float = 0.10
    dh0: float = 0.0
    dphi0: float = 0.0
    gust_tau: float = 2.0
    gust_w: float = 0.2
    gust_v: float = 0.2
    noise_h: float = 0.0
    noise_phi: float = 0.0

    def __post_init__(self):
        pass          # validated by `check()` where it is used (monte_carlo) and by replace()

    def replace(self, **kw) -> "ScenarioDist":
        return dataclasses.replace(self, **kw).check()

    def check(self):
        """Also: z0 below ground, some feasible trajectory, spreads of the right sign."""
        Ranges.check(self)
        if self.z0[1] >= 0:
            raise ValueError(f"dist.z0 must be below ground (negative), got {self.z0}")
        if not feasible(self.z0[1], self.tf[1], self.amax):
            raise ValueError(f"dist: no feasible trajectory (6|z0|/tf^2 <= {self.amax}) in z0 "
                             f"{self.z0}, tf {self.tf}")
        for name in UNCERTAIN + ("dh0", "dphi0", "gust_w", "gust_v", "noise_h", "noise_phi"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"dist.{name} must be a finite spread >= 0, got {v!r}")
        for name in ("m_h", "c_atm", "act_a0", "k12"):
            if getattr(self, name) >= 1:
                raise ValueError(f"dist.{name} = {getattr(self, name)} would allow a "
                                 f"non-positive {name}: relative spreads of positive constants "
                                 f"must be < 1")
        if not (math.isfinite(self.gust_tau) and self.gust_tau > 0):
            raise ValueError(f"dist.gust_tau must be > 0 s, got {self.gust_tau!r}")
        return self


register_pytree_dataclass(ScenarioDist)          # every field a leaf


def mars_dist(**kw) -> ScenarioDist:
    """Mars descents: thrust >= 0 allows at most g_s of downward acceleration, so the cubic's
    peak 6 |z0| / tf^2 is kept below 0.9 g_s (3.34 m/s^2) with tf in [25, 40] s."""
    return ScenarioDist(tf=(25.0, 40.0), amax=0.9 * 3.711).replace(**kw)


class Scenario(NamedTuple):
    z0: Any
    phi0: Any
    tf: Any
    scale: Any       # (len(UNCERTAIN),) multipliers of the uncertain constants
    dh0: Any
    dphi0: Any
    key: Any         # for gusts and sensor noise


def sample_scenarios(key, index, dist: ScenarioDist) -> Scenario:
    """Scenarios number `index` (an int array) of the stream `key`: scenario i depends on
    `fold_in(key, i)` alone."""
    def one(i):
        k = jax.random.split(jax.random.fold_in(key, i), 5)
        dt = jnp.result_type(float)
        u = lambda kk, shape=(): jax.random.uniform(kk, shape, dt)
        tf = dist.tf[0] + (dist.tf[1] - dist.tf[0]) * u(k[0])
        z_lo = jnp.maximum(dist.z0[0], z0_floor(tf, dist.amax))
        z0 = z_lo + (dist.z0[1] - z_lo) * u(k[1])
        phi0 = dist.phi0[0] + (dist.phi0[1] - dist.phi0[0]) * u(k[2])
        spreads = jnp.asarray([getattr(dist, n) for n in UNCERTAIN], dt)
        r = jax.random.uniform(k[3], (len(UNCERTAIN) + 2,), dt, -1.0, 1.0)
        scale = 1.0 + spreads * r[:len(UNCERTAIN)]
        return Scenario(z0, phi0, tf, scale, dist.dh0 * r[-2], dist.dphi0 * r[-1], k[4])
    return jax.vmap(one)(index)


def perturbed_params(params: Params, scale) -> Params:
    """`params` with each UNCERTAIN constant multiplied by `scale[i]` (traceable)."""
    return dataclasses.replace(params, **{n: getattr(params, n) * scale[i]
                                          for i, n in enumerate(UNCERTAIN)})


@dataclasses.dataclass(frozen=True)
class DriftRanges:
    """Monte-Carlo `--drift` (beyond the model contract): each scenario's helicopter drifts during the landing
    (`jaxemu.plants.disturbance.PlantDrift`, a ramp over the landing's tf) with
    c_atm_drift ~ U(-c_atm, c_atm) and thrust_sag ~ U(0, sag), drawn from the scenario's key
    (sub-stream `jaxemu.montecarlo.runner.DRIFT_STREAM`). c_atm, sag [-]: relative."""
    c_atm: float = 0.05
    sag: float = 0.05

    def check(self) -> "DriftRanges":
        import math
        for name in ("c_atm", "sag"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or not 0 <= v < 1:
                raise ValueError(f"drift.{name} must be a number in [0, 1), got {v!r}")
        return self

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def spacecraft_init(traj: Trajectory, params: Params):
    """The spacecraft at rest at the trajectory's start (docs/model.md section 6)."""
    return spacecraft_at_rest(-jnp.asarray(traj.z0), traj.phi0, params)


class LandingType:
    """The scenario type of a `Trajectory` (docs/model.md sections 4 and 6): Eq. 6 tracks
    the trajectory, held after its own round(tf/dt) steps; no landing criterion."""
    required_reference = None

    def parts(self, traj: Trajectory, params: Params, dt: float) -> ScenarioParts:
        desired = HeldTrajectory.for_steps(traj, dt)
        return ScenarioParts(spacecraft_init(traj, params), desired,
                             TrajectoryController(desired), jnp.round(traj.tf / dt))

    def landing(self, traj, x_s_final):
        return None


register_scenario(Trajectory, LandingType())
