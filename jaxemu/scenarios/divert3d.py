"""Divert landings in three dimensions (docs/model.md section 14, "Divert in 3-D"): the
scenario, its feasibility rule, the one check of the tools that fly scenarios from a file or a
sampler, the landing criteria, the ranges with a sampler and a grid, the evaluation file and the
scenario adapter.

A `DivertLanding3D(z0, tf, x1, y1, t_div, phi0=0, pitch0=0)` starts at rest at (x = y = 0,
z = z0, roll phi0, pitch pitch0, yaw 0) aiming at (0, 0); at t_div a hazard detector moves the
target to (x1, y1); the spacecraft must touch down there (z = 0) with zero velocity at tf.
Section 11's rules with |y1| replaced by the divert distance sqrt(x1^2 + y1^2), and its
position-emulation envelope (peak descent 1.5|z0|/tf <= V_ENV). Fields may be scalars or
equally shaped arrays (batched like `DivertLanding`).
"""
from __future__ import annotations

import csv
import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..control.guidance3d import DivertGuidance3D
from ..core.components import is_concrete, register_pytree_dataclass
from ..engine.scenario import ScenarioParts, register_scenario
from ..plants.spacecraft3d import spacecraft3d_at_rest
from .divert import LAND_HEIGHT, LAND_MISS, LAND_SPEED, V_ENV, within_envelope

__all__ = ["DivertLanding3D", "divert_landing_3d", "divert3d_feasible", "divert3d_refusal",
           "check_diverts_3d", "DivertRanges3D", "divert3d_from_unit", "sample_diverts_3d",
           "divert3d_grid", "LandingReport3D", "landing_report_3d", "read_scenarios_3d",
           "DIVERT3D_COLUMNS", "DIVERT3D_OPTIONAL", "Divert3DType"]

#: The evaluation file's columns (docs/model.md section 14) and the optional ones.
DIVERT3D_COLUMNS = ("z0", "tf", "x1", "y1", "t_div")
DIVERT3D_OPTIONAL = ("phi0", "pitch0")
_FIELDS = DIVERT3D_COLUMNS + DIVERT3D_OPTIONAL


@register_pytree_dataclass
@dataclasses.dataclass(frozen=True)
class DivertLanding3D:
    """z0 [m] (positive down: negative above ground), tf [s] touchdown time, (x1, y1) [m] the
    new target (north, east), t_div [s] when it is announced, phi0, pitch0 [rad] the initial
    attitude."""
    z0: Any
    tf: Any
    x1: Any
    y1: Any
    t_div: Any
    phi0: Any = 0.0
    pitch0: Any = 0.0

    @property
    def shape(self):
        return jnp.broadcast_shapes(*(jnp.shape(x) for x in jax.tree_util.tree_leaves(self)))


def divert3d_feasible(z0, tf, x1, y1, t_div, g_s: float = 9.81):
    """docs/model.md section 14: section 11's rule with |y1| replaced by sqrt(x1^2 + y1^2):
    6|z0|/tf^2 <= 0.8 g_s, 0 <= t_div, tf - t_div >= 4 s and 6 sqrt(x1^2 + y1^2)/(tf - t_div)^2
    <= 3 m/s^2 (NumPy or JAX arrays; a relative 1e-6 of slack on the descent and lateral
    rules, as on the envelope, so a float32 draw at their limits, z0 = -0.8 g_s tf^2/6 or the
    target (d cos b, d sin b), is inside)."""
    xp = jnp if any(isinstance(v, jax.Array) for v in (z0, tf, x1, y1, t_div)) else np
    z0, tf, x1, y1, t_div = (xp.asarray(v) for v in (z0, tf, x1, y1, t_div))
    left = tf - t_div
    dist = xp.sqrt(x1**2 + y1**2)
    return ((6.0 * xp.abs(z0) <= 0.8 * g_s * (1.0 + 1e-6) * tf**2) & (t_div >= 0)
            & (left >= 4.0 - 1e-12)
            & (6.0 * dist <= 3.0 * (1.0 + 1e-6) * xp.maximum(left, 1e-9) ** 2))


def _why_infeasible(z0, tf, x1, y1, t_div, g_s):
    if not 6.0 * abs(z0) <= 0.8 * g_s * (1.0 + 1e-6) * tf**2:
        return f"6|z0|/tf^2 = {6 * abs(z0) / tf**2:.3g} > 0.8 g_s = {0.8 * g_s:.3g} m/s^2"
    if not t_div >= 0:
        return f"t_div = {t_div} < 0"
    if not tf - t_div >= 4.0 - 1e-12:
        return f"tf - t_div = {tf - t_div:.3g} s < 4 s"
    return (f"6 sqrt(x1^2 + y1^2)/(tf - t_div)^2 = "
            f"{6 * math.hypot(x1, y1) / (tf - t_div) ** 2:.3g} > 3 m/s^2")


def divert3d_refusal(z0, tf, x1, y1, t_div, g_s: float = 9.81,
                     v_env: float = V_ENV) -> str | None:
    """The one check of a 3-D divert that evaluate, tune and Monte-Carlo fly, for one scenario
    (Python numbers): None when it may be flown, else why not: non-finite, z0 >= 0, tf <= 0,
    "infeasible: <the rule it breaks>" (`divert3d_feasible`) or "beyond the position-emulation
    envelope: <its peak descent>" (`within_envelope`, docs/model.md sections 11 and 14)."""
    vals = dict(z0=z0, tf=tf, x1=x1, y1=y1, t_div=t_div)
    for k, v in vals.items():
        if not math.isfinite(float(v)):
            return f"{k} = {v} is not finite"
    z0, tf, x1, y1, t_div = (float(v) for v in vals.values())
    if not z0 < 0:
        return f"z0 = {z0:g} m must be < 0 (above ground)"
    if not tf > 0:
        return f"tf = {tf:g} s must be > 0"
    if not bool(divert3d_feasible(z0, tf, x1, y1, t_div, g_s)):
        return "infeasible: " + _why_infeasible(z0, tf, x1, y1, t_div, g_s)
    if not bool(within_envelope(z0, tf, v_env)):
        return (f"beyond the position-emulation envelope: peak descent 1.5|z0|/tf = "
                f"{1.5 * abs(z0) / tf:.3g} m/s > v_env = {v_env:g} m/s (docs/model.md section 11)")
    return None


def _flat(landing, names=DIVERT3D_COLUMNS):
    return {k: np.broadcast_to(np.asarray(getattr(landing, k), float), landing.shape).ravel()
            for k in names}


def check_diverts_3d(landing: DivertLanding3D, g_s: float = 9.81, v_env: float = V_ENV,
                     what: str = "scenario") -> None:
    """`divert3d_refusal` on every scenario of a concrete (batched) `DivertLanding3D`: a
    ValueError naming the first refused one ("<what> <i>", 1 = the first) and why."""
    a = _flat(landing)
    for i in range(a["z0"].size):
        v = [a[k][i] for k in DIVERT3D_COLUMNS]
        why = divert3d_refusal(*v, g_s, v_env)
        if why is not None:
            raise ValueError(f"{what} {i + 1} (" + ", ".join(
                f"{k} {x:g}" for k, x in zip(DIVERT3D_COLUMNS, v)) + f"): {why}")


def divert_landing_3d(z0, tf, x1, y1, t_div, phi0=0.0, pitch0=0.0, *,
                      g_s: float = 9.81) -> DivertLanding3D:
    """A `DivertLanding3D`, arguments broadcast together; concrete values are checked: finite,
    z0 < 0, tf > 0, and feasible (`divert3d_feasible` with the spacecraft's g_s), else
    ValueError. The envelope is not checked (`simulate` does not refuse; `check_diverts_3d`)."""
    args = dict(z0=z0, tf=tf, x1=x1, y1=y1, t_div=t_div, phi0=phi0, pitch0=pitch0)
    try:
        shape = np.broadcast_shapes(*(np.shape(v) for v in args.values()))
    except ValueError:
        raise ValueError("divert_landing_3d: argument shapes do not broadcast: " + ", ".join(
            f"{k}{np.shape(v)}" for k, v in args.items())) from None
    if is_concrete(args):
        a = {k: np.broadcast_to(np.asarray(v, float), shape).ravel() for k, v in args.items()}
        for k, v in a.items():
            if not np.all(np.isfinite(v)):
                raise ValueError(f"divert_landing_3d: {k} must be finite, got {args[k]!r}")
        if np.any(a["z0"] >= 0):
            raise ValueError(f"divert_landing_3d: z0 must be < 0 (above ground), got {z0!r}")
        if np.any(a["tf"] <= 0):
            raise ValueError(f"divert_landing_3d: tf must be > 0 s, got {tf!r}")
        ok = divert3d_feasible(*(a[k] for k in DIVERT3D_COLUMNS), g_s)
        if not np.all(ok):
            i = int(np.argmin(ok))
            raise ValueError(f"divert_landing_3d: scenario {i} is infeasible: " + _why_infeasible(
                *(a[k][i] for k in DIVERT3D_COLUMNS), g_s))
    if shape == ():
        return DivertLanding3D(**args)
    return DivertLanding3D(**{k: jnp.broadcast_to(jnp.asarray(v, jnp.result_type(float)), shape)
                              for k, v in args.items()})


@dataclasses.dataclass(frozen=True)
class DivertRanges3D:
    """Ranges of 3-D divert scenarios (feasible part only): z0 [m], tf [s], t_div as a fraction
    of tf - 4 s, the divert distance sqrt(x1^2 + y1^2) [m] (also bounded by the lateral rule),
    its bearing atan2(y1, x1) [rad] (uniform over the range: the target's direction), phi0,
    pitch0 [rad], and max_descent [m/s] (the position-emulation envelope, V_ENV by default and
    never above it). Refused (ValueError) as `DivertRanges`: non-finite or reversed ranges,
    z0 not below ground, tf[0] < 4 s, a negative distance, max_descent outside (0, V_ENV], and
    ranges of which no scenario may be flown at their most constrained corner (tf = tf[0],
    z0 = z0[1], the latest t_div, the smallest distance)."""
    z0: tuple = (-150.0, -30.0)
    tf: tuple = (10.0, 30.0)
    t_div_fraction: tuple = (0.0, 1.0)
    distance: tuple = (0.0, 60.0)
    bearing: tuple = (-math.pi, math.pi)
    phi0: tuple = (0.0, 0.0)
    pitch0: tuple = (0.0, 0.0)
    max_descent: float = V_ENV

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if f.name != "max_descent":
                lo, hi = getattr(self, f.name)
                if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                    raise ValueError(f"divert {f.name} range must be finite with lo <= hi, "
                                     f"got {(lo, hi)}")
        if self.z0[1] >= 0 or self.tf[0] < 4:
            raise ValueError("divert ranges need z0 < 0 and tf >= 4 s")
        if not 0 <= self.t_div_fraction[0] <= self.t_div_fraction[1] <= 1:
            raise ValueError(f"t_div_fraction must lie in [0, 1], got {self.t_div_fraction}")
        if self.distance[0] < 0:
            raise ValueError(f"the divert distance range must be >= 0, got {self.distance}")
        if not 0 < self.max_descent <= V_ENV:
            raise ValueError(f"max_descent must lie in (0, v_env = {V_ENV:g}] m/s (the "
                             f"position-emulation envelope, docs/model.md section 11), got "
                             f"{self.max_descent}")
        self.check()

    def check(self, g_s: float = 9.81) -> "DivertRanges3D":
        """The corner check of the class docstring with the spacecraft's g_s. Returns self."""
        tf = self.tf[0]
        t_div = self.t_div_fraction[1] * (tf - 4.0)
        d = self.distance[0]
        why = divert3d_refusal(self.z0[1], tf, d, 0.0, t_div, g_s, v_env=self.max_descent)
        if why is not None:
            raise ValueError(f"divert ranges z0 {self.z0}, tf {self.tf}, distance "
                             f"{self.distance}, t_div_fraction {self.t_div_fraction}: no "
                             f"scenario at tf = {tf:g} s may be flown (z0 = {self.z0[1]:g} m, "
                             f"distance {d:g} m, t_div = {t_div:g} s): {why}")
        return self

    def to_dict(self) -> dict:
        return {f.name: (list(v) if isinstance(v, tuple) else float(v))
                for f in dataclasses.fields(self) for v in [getattr(self, f.name)]}

    @classmethod
    def from_dict(cls, d: dict) -> "DivertRanges3D":
        return cls(**{k: (tuple(map(float, v)) if isinstance(v, list) else float(v))
                      for k, v in d.items()})


def divert3d_from_unit(u, r: DivertRanges3D, g_s: float = 9.81) -> DivertLanding3D:
    """The scenario at unit coordinates u = (u_tf, u_z0, u_tdiv, u_distance, u_bearing,
    u_phi0, u_pitch0) in [0, 1]^7 (as `divert_from_unit`): tf on its range, z0 on the feasible
    part given tf and max_descent, t_div on its fraction of [0, tf - 4], the distance on the
    feasible part given tf - t_div, the bearing, phi0 and pitch0 on their ranges. Every such
    scenario is feasible."""
    lin = lambda rng, v: rng[0] + (rng[1] - rng[0]) * v
    tf = lin(r.tf, u[..., 0])
    z_lo = jnp.maximum(jnp.maximum(r.z0[0], -0.8 * g_s * tf**2 / 6.0), -r.max_descent * tf / 1.5)
    z_hi = jnp.maximum(jnp.minimum(r.z0[1], -1e-3), z_lo)
    z0 = z_lo + (z_hi - z_lo) * u[..., 1]
    t_div = lin(r.t_div_fraction, u[..., 2]) * (tf - 4.0)
    dmax = 3.0 * (tf - t_div) ** 2 / 6.0
    d_lo, d_hi = jnp.minimum(r.distance[0], dmax), jnp.minimum(r.distance[1], dmax)
    d = d_lo + (d_hi - d_lo) * u[..., 3]
    b = lin(r.bearing, u[..., 4])
    return DivertLanding3D(z0, tf, d * jnp.cos(b), d * jnp.sin(b), t_div, lin(r.phi0, u[..., 5]),
                           lin(r.pitch0, u[..., 6]))


def sample_diverts_3d(key, index, r: DivertRanges3D, g_s: float = 9.81) -> DivertLanding3D:
    """Scenarios number `index` of the stream `key` (scenario i from fold_in(key, i) alone),
    uniform in the unit coordinates of `divert3d_from_unit`, so each is feasible."""
    dt = jnp.result_type(float)
    u = jax.vmap(lambda i: jax.random.uniform(jax.random.fold_in(key, i), (7,), dt))(
        jnp.asarray(index))
    return divert3d_from_unit(u, r, g_s)


def divert3d_grid(r: DivertRanges3D, shape=(3, 3, 3, 3, 4), g_s: float = 9.81,
                  edges: bool = False) -> DivertLanding3D:
    """Cell centres of a grid in the unit coordinates (tf, z0, t_div, distance, bearing; phi0
    and pitch0 at the middle of their ranges), every scenario feasible; with `edges` the grid's
    nodes from 0 to 1 (a size of 1: 0), so the envelope's edges are in it: tf at both ends, z0
    at the feasible part's ends (peak descent max_descent where that binds), t_div = 0 and
    tf - 4 s, the distance at its range's ends or the lateral rule's limit. The bearing axis
    takes cell centres either way (0 and 2 pi are one direction)."""
    axes = [np.linspace(0.0, 1.0, k) if edges and i < 4 else (np.arange(k) + 0.5) / k
            for i, k in enumerate(shape)]
    U = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")] +
                 [np.full(int(np.prod(shape)), 0.5)] * 2, axis=-1)
    return divert3d_from_unit(jnp.asarray(U, jnp.result_type(float)), r, g_s)


class LandingReport3D(NamedTuple):
    """docs/model.md section 14's landing of one 3-D divert, from the spacecraft state at tf."""
    miss: Any        # sqrt((x_s - x1)^2 + (y_s - y1)^2) [m]
    height: Any      # |z_s| [m]
    speed: Any       # |v| [m/s]
    landed: Any      # all three within LAND_MISS, LAND_HEIGHT, LAND_SPEED (0.5 each)


def landing_report_3d(x_s_final, landing: DivertLanding3D) -> LandingReport3D:
    """The landing criteria of docs/model.md section 14 for the `SpacecraftState3D` at tf."""
    x = x_s_final
    miss = jnp.sqrt((x.x - landing.x1) ** 2 + (x.y - landing.y1) ** 2)
    height = jnp.abs(x.z)
    speed = jnp.sqrt(x.vx**2 + x.vy**2 + x.vz**2)
    return LandingReport3D(miss, height, speed,
                           (miss <= LAND_MISS) & (height <= LAND_HEIGHT) & (speed <= LAND_SPEED))


def _read_rows(path):
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
            header = list(rows[0].keys()) if rows else []
    except OSError as e:
        raise ValueError(f"cannot read scenarios file {path!r}: {e.strerror}") from None
    missing = [c for c in DIVERT3D_COLUMNS if c not in header]
    if not rows or missing:
        raise ValueError(f"scenarios file {path!r} needs a header with columns "
                         f"{','.join(DIVERT3D_COLUMNS)} (optional phi0, pitch0)"
                         + (f"; missing {missing}" if rows else "; it has no rows"))
    return rows, header


def read_scenarios_3d(path: str, g_s: float = 9.81) -> DivertLanding3D:
    """The 3-D evaluation file (docs/model.md section 14): CSV with header z0,tf,x1,y1,t_div
    (optional phi0, pitch0), one scenario a row. A missing column, a non-numeric or non-finite
    value, t_div >= tf, or a row `divert3d_refusal` refuses (infeasible, or beyond the
    position-emulation envelope) is a ValueError naming the file and the row (1 = the first
    data row)."""
    rows, header = _read_rows(path)
    cols = [c for c in _FIELDS if c in header]
    vals = []
    for i, row in enumerate(rows, start=1):
        try:
            v = {c: float(row[c]) for c in cols}
        except (TypeError, ValueError):
            raise ValueError(f"{path}: row {i}: non-numeric value in {dict(row)}") from None
        if not all(math.isfinite(x) for x in v.values()):
            raise ValueError(f"{path}: row {i}: non-finite value in {dict(row)}")
        if not v["z0"] < 0 or not v["tf"] > 0:
            raise ValueError(f"{path}: row {i}: needs z0 < 0 and tf > 0, got z0 {v['z0']}, "
                             f"tf {v['tf']}")
        if not v["t_div"] < v["tf"]:
            raise ValueError(f"{path}: row {i}: t_div = {v['t_div']} must be < tf = {v['tf']}")
        why = divert3d_refusal(*(v[k] for k in DIVERT3D_COLUMNS), g_s)
        if why is not None:
            raise ValueError(f"{path}: row {i}: {why}")
        vals.append([v.get(k, 0.0) for k in _FIELDS])
    a = np.array(vals, float)
    return divert_landing_3d(*(a[:, j] for j in range(len(_FIELDS))), g_s=g_s)


class Divert3DType:
    """The scenario type of a `DivertLanding3D` (docs/model.md section 14): the built-in
    `DivertGuidance3D` flies it from rest at x = y = 0, yaw 0; no desired trajectory, so the
    reference sticks invert the spacecraft's simulated state; landed by `landing_report_3d`."""
    required_reference = "spacecraft"
    dims = 3

    def parts(self, d: DivertLanding3D, params, dt: float) -> ScenarioParts:
        x_s0 = spacecraft3d_at_rest(-jnp.asarray(d.z0), d.phi0, d.pitch0, params)
        return ScenarioParts(x_s0, None, DivertGuidance3D(d, dt=dt), jnp.round(d.tf / dt))

    def landing(self, d: DivertLanding3D, x_s_final) -> LandingReport3D:
        return landing_report_3d(x_s_final, d)


register_scenario(DivertLanding3D, Divert3DType())
