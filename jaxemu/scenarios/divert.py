"""Divert landings (docs/model.md section 11): the scenario, its feasibility rule, the landing
criteria, the scenario ranges with a sampler, and the evaluation file.

A `DivertLanding(z0, tf, y1, t_div, phi0=0)` starts at rest at (y = 0, h = -z0, phi = phi0)
aiming at y = 0; at t_div a hazard detector moves the target to y1; the spacecraft must touch
down at (y1, h = 0) with zero velocity at tf. Fields may be scalars or equally shaped arrays
(batched like `Trajectory`).
"""
from __future__ import annotations

import csv
import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..control.guidance import DivertGuidance
from ..core.components import is_concrete, register_pytree_dataclass
from ..engine.scenario import ScenarioParts, register_scenario
from ..plants.spacecraft import spacecraft_at_rest

__all__ = ["DivertLanding", "divert_landing", "divert_feasible", "within_envelope",
           "divert_refusal", "check_diverts", "V_ENV", "DivertRanges",
           "sample_diverts", "divert_from_unit", "divert_grid", "LandingReport", "landing_report", "read_scenarios",
           "DIVERT_COLUMNS", "LAND_MISS", "LAND_SPEED", "LAND_HEIGHT"]

#: docs/model.md section 11's landing criteria at tf: |y_s - y1| <= LAND_MISS [m], |z_s| <= LAND_HEIGHT [m],
#: speed sqrt((w cos phi)^2 + v_y^2) <= LAND_SPEED [m/s].
LAND_MISS = 0.5
LAND_HEIGHT = 0.5
LAND_SPEED = 0.5
#: The evaluation file's columns (docs/model.md section 11); phi0 is optional.
DIVERT_COLUMNS = ("z0", "tf", "y1", "t_div")
#: docs/model.md section 11's position-emulation envelope [m/s]: a divert is emulable in position
#: only while its peak descent rate 1.5|z0|/tf (the rest-to-rest cubic's, at tf/2) is at most
#: V_ENV. The helicopter's rotor thrust g_h + d2h - z_w dh, and with it the lateral authority of
#: track="position", vanishes as its descent nears its terminal speed g_h/|z_w| (14.4 m/s).
#: Evaluate, tune and Monte-Carlo refuse a scenario beyond it as an infeasible one
#: (`divert_refusal`); `simulate` and `divert_landing` do not.
V_ENV = 8.0


@register_pytree_dataclass
@dataclasses.dataclass(frozen=True)
class DivertLanding:
    """z0 [m] (positive down: negative above ground), tf [s] touchdown time, y1 [m] the new
    target, t_div [s] when it is announced, phi0 [rad] initial roll."""
    z0: Any
    tf: Any
    y1: Any
    t_div: Any
    phi0: Any = 0.0

    @property
    def shape(self):
        return jnp.broadcast_shapes(*(jnp.shape(x) for x in jax.tree_util.tree_leaves(self)))


def divert_feasible(z0, tf, y1, t_div, g_s: float = 9.81):
    """docs/model.md section 11: 6|z0|/tf^2 <= 0.8 g_s, 0 <= t_div, tf - t_div >= 4 s and
    6|y1|/(tf - t_div)^2 <= 3 m/s^2 (NumPy or JAX arrays; a hair of slack for rounding)."""
    xp = jnp if any(isinstance(v, jax.Array) for v in (z0, tf, y1, t_div)) else np
    z0, tf, y1, t_div = (xp.asarray(v) for v in (z0, tf, y1, t_div))
    left = tf - t_div
    return ((6.0 * xp.abs(z0) / tf**2 <= 0.8 * g_s + 1e-12) & (t_div >= 0)
            & (left >= 4.0 - 1e-12) & (6.0 * xp.abs(y1) / xp.maximum(left, 1e-9) ** 2
                                      <= 3.0 + 1e-12))


def within_envelope(z0, tf, v_env: float = V_ENV):
    """docs/model.md section 11's position-emulation envelope: peak descent 1.5|z0|/tf <= v_env
    (default V_ENV = 8 m/s; NumPy or JAX arrays; a relative 1e-6 of slack for rounding, so a
    float32 draw at the edge, -v_env tf/1.5, is inside)."""
    xp = jnp if any(isinstance(v, jax.Array) for v in (z0, tf)) else np
    z0, tf = xp.asarray(z0), xp.asarray(tf)
    return 1.5 * xp.abs(z0) <= v_env * (1.0 + 1e-6) * tf


def _why_infeasible(z0, tf, y1, t_div, g_s):
    if not 6.0 * abs(z0) / tf**2 <= 0.8 * g_s + 1e-12:
        return f"6|z0|/tf^2 = {6 * abs(z0) / tf**2:.3g} > 0.8 g_s = {0.8 * g_s:.3g} m/s^2"
    if not t_div >= 0:
        return f"t_div = {t_div} < 0"
    if not tf - t_div >= 4.0 - 1e-12:
        return f"tf - t_div = {tf - t_div:.3g} s < 4 s"
    return f"6|y1|/(tf - t_div)^2 = {6 * abs(y1) / (tf - t_div) ** 2:.3g} > 3 m/s^2"


def divert_refusal(z0, tf, y1, t_div, g_s: float = 9.81, v_env: float = V_ENV) -> str | None:
    """The one check of a divert scenario that evaluate, tune and Monte-Carlo fly (docs/model.md
    section 11), for one scenario (Python numbers): None when it may be flown, else why not:
    "infeasible: <the rule it breaks>" (`divert_feasible`) or "beyond the position-emulation
    envelope: <its peak descent>" (`within_envelope`, v_env default V_ENV = 8 m/s). Also
    refuses non-finite values, z0 >= 0 (not above ground) and tf <= 0."""
    vals = dict(z0=z0, tf=tf, y1=y1, t_div=t_div)
    for k, v in vals.items():
        if not math.isfinite(float(v)):
            return f"{k} = {v} is not finite"
    z0, tf, y1, t_div = (float(v) for v in vals.values())
    if not z0 < 0:
        return f"z0 = {z0:g} m must be < 0 (above ground)"
    if not tf > 0:
        return f"tf = {tf:g} s must be > 0"
    if not bool(divert_feasible(z0, tf, y1, t_div, g_s)):
        return "infeasible: " + _why_infeasible(z0, tf, y1, t_div, g_s)
    if not bool(within_envelope(z0, tf, v_env)):
        return (f"beyond the position-emulation envelope: peak descent 1.5|z0|/tf = "
                f"{1.5 * abs(z0) / tf:.3g} m/s > v_env = {v_env:g} m/s (docs/model.md section 11)")
    return None


def check_diverts(landing: "DivertLanding", g_s: float = 9.81, v_env: float = V_ENV,
                  what: str = "scenario") -> None:
    """`divert_refusal` on every scenario of a concrete (batched) `DivertLanding`: a ValueError
    naming the first refused one ("<what> <i>", 1 = the first) and why; None when all may be
    flown."""
    a = {k: np.broadcast_to(np.asarray(getattr(landing, k), float), landing.shape).ravel()
         for k in ("z0", "tf", "y1", "t_div")}
    for i in range(a["z0"].size):
        why = divert_refusal(a["z0"][i], a["tf"][i], a["y1"][i], a["t_div"][i], g_s, v_env)
        if why is not None:
            raise ValueError(f"{what} {i + 1} (z0 {a['z0'][i]:g}, tf {a['tf'][i]:g}, y1 "
                             f"{a['y1'][i]:g}, t_div {a['t_div'][i]:g}): {why}")


def divert_landing(z0, tf, y1, t_div, phi0=0.0, *, g_s: float = 9.81) -> DivertLanding:
    """A `DivertLanding`, arguments broadcast together; concrete values are checked: finite,
    z0 < 0, tf > 0, and feasible (docs/model.md section 11, with the spacecraft's g_s), else ValueError."""
    args = dict(z0=z0, tf=tf, y1=y1, t_div=t_div, phi0=phi0)
    try:
        shape = np.broadcast_shapes(*(np.shape(v) for v in args.values()))
    except ValueError:
        raise ValueError("divert_landing: argument shapes do not broadcast: " + ", ".join(
            f"{k}{np.shape(v)}" for k, v in args.items())) from None
    if is_concrete(args):
        a = {k: np.broadcast_to(np.asarray(v, float), shape).ravel() for k, v in args.items()}
        for k, v in a.items():
            if not np.all(np.isfinite(v)):
                raise ValueError(f"divert_landing: {k} must be finite, got {args[k]!r}")
        if np.any(a["z0"] >= 0):
            raise ValueError(f"divert_landing: z0 must be < 0 (above ground), got {z0!r}")
        if np.any(a["tf"] <= 0):
            raise ValueError(f"divert_landing: tf must be > 0 s, got {tf!r}")
        ok = divert_feasible(a["z0"], a["tf"], a["y1"], a["t_div"], g_s)
        if not np.all(ok):
            i = int(np.argmin(ok))
            raise ValueError(f"divert_landing: scenario {i} is infeasible: " + _why_infeasible(
                a["z0"][i], a["tf"][i], a["y1"][i], a["t_div"][i], g_s))
    if shape == ():
        return DivertLanding(**args)
    return DivertLanding(**{k: jnp.broadcast_to(jnp.asarray(v, jnp.result_type(float)), shape)
                            for k, v in args.items()})


@dataclasses.dataclass(frozen=True)
class DivertRanges:
    """Ranges of the divert scenarios for tuning batches, held-out grids and Monte-Carlo
    (feasible part only): z0 [m], tf [s], t_div as a fraction of tf - 4 s (the latest
    announcement that leaves 4 s), y1 [m] (|y1| also bounded by the lateral rule), phi0
    [rad], and max_descent [m/s], the bound on the cubic-like descent's peak rate 1.5 |z0| / tf:
    docs/model.md section 11's position-emulation envelope, V_ENV = 8 m/s by default and never
    above it (the helicopter's rotor thrust T_h = g_h + d2h - z_w dh falls with the descent
    rate, zero at its terminal speed g_h/|z_w| = 14 m/s, and with it the lateral acceleration
    any roll can give; docs/divert.md: the envelope).

    Refused (ValueError): a non-finite or reversed range, z0 not below ground, tf[0] < 4 s,
    max_descent outside (0, V_ENV], and ranges of which no scenario may be flown at their most
    constrained corner (tf = tf[0], z0 = z0[1], the latest t_div, the y1 of the range nearest
    0: `divert_refusal` with v_env = max_descent), where the sampler would otherwise leave the
    range. At every other tf and t_div the feasible part of each range is then not empty."""
    z0: tuple = (-150.0, -30.0)
    tf: tuple = (10.0, 30.0)
    t_div_fraction: tuple = (0.0, 1.0)
    y1: tuple = (-60.0, 60.0)
    phi0: tuple = (0.0, 0.0)
    max_descent: float = V_ENV

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if f.name == "max_descent":
                continue
            lo, hi = getattr(self, f.name)
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                raise ValueError(f"divert {f.name} range must be finite with lo <= hi, got "
                                 f"{(lo, hi)}")
        if self.z0[1] >= 0 or self.tf[0] < 4:
            raise ValueError("divert ranges need z0 < 0 and tf >= 4 s")
        if not 0 <= self.t_div_fraction[0] <= self.t_div_fraction[1] <= 1:
            raise ValueError(f"t_div_fraction must lie in [0, 1], got {self.t_div_fraction}")
        if not 0 < self.max_descent <= V_ENV:
            raise ValueError(f"max_descent must lie in (0, v_env = {V_ENV:g}] m/s (the "
                             f"position-emulation envelope, docs/model.md section 11), got "
                             f"{self.max_descent}")
        self.check()

    def check(self, g_s: float = 9.81) -> "DivertRanges":
        """The corner check of the class docstring with the spacecraft's g_s (construction
        checks with the paper's 9.81 m/s^2; a caller on another plant, e.g. the mars preset,
        calls this with its own). Returns self; ValueError when refused."""
        tf = self.tf[0]
        t_div = self.t_div_fraction[1] * (tf - 4.0)
        y1 = min(max(0.0, self.y1[0]), self.y1[1])
        why = divert_refusal(self.z0[1], tf, y1, t_div, g_s, v_env=self.max_descent)
        if why is not None:
            raise ValueError(f"divert ranges z0 {self.z0}, tf {self.tf}, y1 {self.y1}, "
                             f"t_div_fraction {self.t_div_fraction}: no scenario at tf = {tf:g} s "
                             f"may be flown (z0 = {self.z0[1]:g} m, y1 = {y1:g} m, t_div = "
                             f"{t_div:g} s): {why}")
        return self

    def to_dict(self) -> dict:
        return {f.name: (list(v) if isinstance(v, tuple) else float(v))
                for f in dataclasses.fields(self) for v in [getattr(self, f.name)]}

    @classmethod
    def from_dict(cls, d: dict) -> "DivertRanges":
        return cls(**{k: (tuple(map(float, v)) if isinstance(v, list) else float(v))
                      for k, v in d.items()})


def divert_from_unit(u, r: DivertRanges, g_s: float = 9.81) -> DivertLanding:
    """The scenario at unit coordinates u = (u_tf, u_z0, u_tdiv, u_y1, u_phi0) in [0, 1]^5:
    tf on its range, z0 on the feasible part of its range given tf (the model's rule and
    max_descent), t_div on its fraction range of [0, tf - 4], y1 on the feasible part of its
    range given tf - t_div, phi0 on its range. Every such scenario is feasible."""
    u_tf, u_z, u_f, u_y, u_p = (u[..., i] for i in range(5))
    tf = r.tf[0] + (r.tf[1] - r.tf[0]) * u_tf
    z_lo = jnp.maximum(jnp.maximum(r.z0[0], -0.8 * g_s * tf**2 / 6.0),
                       -r.max_descent * tf / 1.5)
    z_hi = jnp.maximum(jnp.minimum(r.z0[1], -1e-3), z_lo)
    z0 = z_lo + (z_hi - z_lo) * u_z
    fr = r.t_div_fraction[0] + (r.t_div_fraction[1] - r.t_div_fraction[0]) * u_f
    t_div = fr * (tf - 4.0)
    ymax = 3.0 * (tf - t_div) ** 2 / 6.0
    y_lo, y_hi = jnp.maximum(r.y1[0], -ymax), jnp.minimum(r.y1[1], ymax)
    y1 = y_lo + (y_hi - y_lo) * u_y
    phi0 = r.phi0[0] + (r.phi0[1] - r.phi0[0]) * u_p
    return DivertLanding(z0, tf, y1, t_div, phi0)


def sample_diverts(key, index, r: DivertRanges, g_s: float = 9.81) -> DivertLanding:
    """Scenarios number `index` of the stream `key` (scenario i from fold_in(key, i) alone),
    uniform in the unit coordinates of `divert_from_unit`, so each is feasible."""
    dt = jnp.result_type(float)
    u = jax.vmap(lambda i: jax.random.uniform(jax.random.fold_in(key, i), (5,), dt))(
        jnp.asarray(index))
    return divert_from_unit(u, r, g_s)


def divert_grid(r: DivertRanges, shape=(4, 4, 3, 4), g_s: float = 9.81,
                edges: bool = False) -> DivertLanding:
    """Cell centres of a grid in the unit coordinates (tf, z0, t_div, y1; phi0 at the middle
    of its range): never a random draw's exact point, every scenario feasible. With `edges`,
    the grid's nodes from 0 to 1 instead (a size of 1: 0): the envelope's edges are in it,
    tf = tf[0] and tf[1], z0 at the feasible part's ends (peak descent max_descent where that
    binds), t_div = 0 and tf - 4 s, y1 at its range's ends or the lateral rule's limit."""
    axes = [np.linspace(0.0, 1.0, k) if edges else (np.arange(k) + 0.5) / k for k in shape]
    U = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")] +
                 [np.full(int(np.prod(shape)), 0.5)], axis=-1)
    d = divert_from_unit(jnp.asarray(U, jnp.result_type(float)), r, g_s)
    return jax.tree_util.tree_map(lambda a: jnp.asarray(a), d)


class LandingReport(NamedTuple):
    """docs/model.md section 11's landing of one scenario, from the spacecraft state at tf."""
    miss_y: Any          # |y_s(tf) - y1| [m]
    height: Any          # |z_s(tf)| [m]
    speed: Any           # sqrt((w cos phi)^2 + v_y^2) at tf [m/s]
    landed: Any          # all three within LAND_MISS, LAND_HEIGHT, LAND_SPEED


def landing_report(x_s_final, landing: DivertLanding) -> LandingReport:
    """The landing criteria of docs/model.md section 11 for the spacecraft state at tf."""
    miss = jnp.abs(x_s_final.y - landing.y1)
    height = jnp.abs(x_s_final.h)
    speed = jnp.sqrt((x_s_final.w * jnp.cos(x_s_final.phi)) ** 2 + x_s_final.v_y**2)
    return LandingReport(miss, height, speed,
                         (miss <= LAND_MISS) & (height <= LAND_HEIGHT) & (speed <= LAND_SPEED))


def read_scenarios(path: str, g_s: float = 9.81) -> DivertLanding:
    """The evaluation file (docs/model.md section 11): CSV with header z0,tf,y1,t_div (optional phi0), one
    scenario a row. A missing column, a non-numeric or non-finite value, t_div >= tf, or a row
    `divert_refusal` refuses (infeasible, or beyond the position-emulation envelope V_ENV) is a
    ValueError naming the file and the row (1 = the first data row)."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
            header = rows[0].keys() if rows else []
    except OSError as e:
        raise ValueError(f"cannot read scenarios file {path!r}: {e.strerror}") from None
    missing = [c for c in DIVERT_COLUMNS if c not in header]
    if not rows or missing:
        raise ValueError(f"scenarios file {path!r} needs a header with columns "
                         f"{','.join(DIVERT_COLUMNS)} (optional phi0)"
                         + (f"; missing {missing}" if rows else "; it has no rows"))
    cols = DIVERT_COLUMNS + (("phi0",) if "phi0" in header else ())
    vals = []
    for i, row in enumerate(rows, start=1):
        try:
            v = [float(row[c]) for c in cols]
        except (TypeError, ValueError):
            raise ValueError(f"{path}: row {i}: non-numeric value in {dict(row)}") from None
        if not all(math.isfinite(x) for x in v):
            raise ValueError(f"{path}: row {i}: non-finite value in {dict(row)}")
        z0, tf, y1, t_div = v[:4]
        if not z0 < 0 or not tf > 0:
            raise ValueError(f"{path}: row {i}: needs z0 < 0 and tf > 0, got z0 {z0}, tf {tf}")
        if not t_div < tf:
            raise ValueError(f"{path}: row {i}: t_div = {t_div} must be < tf = {tf}")
        why = divert_refusal(z0, tf, y1, t_div, g_s)
        if why is not None:
            raise ValueError(f"{path}: row {i}: {why}")
        vals.append(v + ([0.0] if len(v) == 4 else []))
    a = np.array(vals, float)
    return divert_landing(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], g_s=g_s)


class DivertType:
    """The scenario type of a `DivertLanding` (docs/model.md section 11): the built-in
    `DivertGuidance` flies it from rest at y = 0; no desired trajectory, so the reference
    sticks invert the spacecraft's simulated state; landed by `landing_report`."""
    required_reference = "spacecraft"

    def parts(self, d: DivertLanding, params, dt: float) -> ScenarioParts:
        return ScenarioParts(spacecraft_at_rest(-jnp.asarray(d.z0), d.phi0, params), None,
                             DivertGuidance(d, dt=dt), jnp.round(d.tf / dt))

    def landing(self, d: DivertLanding, x_s_final) -> LandingReport:
        return landing_report(x_s_final, d)


register_scenario(DivertLanding, DivertType())
