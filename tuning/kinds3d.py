"""The 3-D scenario kinds of the tuner and the evaluator (docs/3d.md): `landing3d`, the
3-D landings over `jaxemu.Ranges3D` (z0, phi0, pitch0, tf), and `divert3d`, the 3-D divert
landings over `DivertRanges3D`, registered as `tuning.kinds` does the planar ones; a config
with `dims = 3` picks them (`TuneConfig.kind`).

A 3-D landing batch is the planar batch of the same ranges (z0, phi0, tf: random draws,
grid or held-out cell centres, feasible ones only) with the pitch drawn on its own key
(`fold_in(key, 3)`), or on the grid a pitch axis of its own.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import jaxemu as je
from jaxemu.scenarios.divert3d import (DivertLanding3D, DivertRanges3D, divert3d_grid,
                                       sample_diverts_3d)
from jaxemu.scenarios.landing3d import Ranges3D

from . import batches
from .kinds import ScenarioKind, register_kind

__all__ = ["LANDING3D_COLUMNS", "read_cases_3d"]

LANDING3D_COLUMNS = ("z0", "phi0", "pitch0", "tf")


def _traj3d(z0, phi0, pitch0, tf):
    f = lambda a: np.asarray(a, float)
    return je.landing_trajectory_3d(f(z0), f(phi0), f(pitch0), f(tf))


def _random(key, n, r: Ranges3D):
    planar = batches.random_batch(key, n, r.ranges)
    u = np.asarray(jax.random.uniform(jax.random.fold_in(key, 3), (n,), dtype=np.float32), float)
    pitch = r.pitch0[0] + (r.pitch0[1] - r.pitch0[0]) * u
    return _traj3d(*batches.as_arrays(planar)[:2], pitch, batches.as_arrays(planar)[2])


def _with_pitch(planar, pitch_axis):
    z0, phi0, tf = batches.as_arrays(planar)
    k = len(pitch_axis)
    rep = lambda a: np.repeat(a, k)
    return _traj3d(rep(z0), rep(phi0), np.tile(pitch_axis, len(z0)), rep(tf))


def _axis(lo, hi, k, midpoints):
    if hi == lo or k == 1:
        return np.array([(lo + hi) / 2])
    if midpoints:
        e = np.linspace(lo, hi, k + 1)
        return (e[:-1] + e[1:]) / 2
    return np.linspace(lo, hi, k)


def _grid(r: Ranges3D, n):
    k = max(2, round(n ** 0.25))
    return _with_pitch(batches.grid_batch(r.ranges, (k, k, k)), _axis(*r.pitch0, k, False))


def _heldout(r: Ranges3D, train=None):
    """Cell centres of a 6 x 5 x 4 planar grid times 3 pitch centres: never a training node
    (a random draw meets a centre with probability 0; the planar rule removes clashes)."""
    planar = batches.heldout_batch(r.ranges, None, shape=(6, 5, 4))
    return _with_pitch(planar, _axis(*r.pitch0, 3, True))


def _robust(key, n, r, draw):
    """The fresh 3-D landings of a robust step: `draw` = (planar `Scenario`s, `Extras3D`)."""
    sc, ex = draw
    return je.landing_trajectory_3d(sc.z0, sc.phi0, ex.pitch0, sc.tf)


def _divert_robust(key, n, r, draw):
    """The fresh 3-D diverts of a robust step (as the planar divert kind: fold_in(key, 1))."""
    return sample_diverts_3d(jax.random.fold_in(key, 1), jnp.arange(n), r)


def _columns(cols):
    return je.landing_trajectory_3d(*(jnp.asarray(cols[k]) for k in LANDING3D_COLUMNS))


def _plot(r, sc, case, mode, path):
    from jaxemu.io.plots3d import plot_rollout_3d
    e = je.tracking_errors(r)
    title = (f"Worst held-out 3-D case with tuned gains ({mode} mode): z0 = {case['z0']:.0f} m, "
             f"phi0 = {case['phi0']:.3f} rad, pitch0 = {case['pitch0']:.3f} rad, tf = "
             f"{case['tf']:.1f} s, max|e_z| = {float(e.max_ez):.3g} m")
    return plot_rollout_3d(r, path, title)


def read_cases_3d(path: str, amax: float = Ranges3D.amax):
    """3-D cases from a CSV with header z0,phi0,pitch0,tf (the planar rules, row-numbered
    errors: `batches.read_cases`)."""
    return batches.read_cases(path, amax, columns=LANDING3D_COLUMNS, build=_traj3d)


def _divert_columns(cols):
    names = ("z0", "tf", "x1", "y1", "t_div", "phi0", "pitch0")
    return DivertLanding3D(*(jnp.asarray(cols[k]) for k in names))


def _divert_plot(r, sc, case, mode, path):
    from jaxemu.io.plots3d import plot_rollout_3d
    e = je.tracking_errors(r)
    title = (f"Worst held-out 3-D divert: z0 = {case['z0']:.0f} m, tf = {case['tf']:.1f} s, "
             f"target ({case['x1']:.1f}, {case['y1']:.1f}) m at t_div = {case['t_div']:.1f} s;"
             f" max|e_z| {float(e.max_ez):.3g} m, horizontal {float(e.max_ehor):.3g} m")
    return plot_rollout_3d(r, path, title)


def _divert_grid(r: DivertRanges3D, n):
    """The edge-to-edge grid (`divert3d_grid(edges=True)`: the envelope's edges in it) of
    about n scenarios: k nodes on each of tf, z0, t_div, distance and k bearing cell centres,
    k = max(2, round(n^(1/5)))."""
    k = max(2, round(n ** 0.2))
    return divert3d_grid(r, shape=(k,) * 5, edges=True)


register_kind(ScenarioKind(
    "landing3d", je.Trajectory3D, "ranges3d", Ranges3D, LANDING3D_COLUMNS, None,
    train=_random, grid=_grid, heldout=_heldout, robust=_robust, from_columns=_columns,
    plot=_plot))
register_kind(ScenarioKind(
    "divert3d", DivertLanding3D, "divert_ranges3d", DivertRanges3D,
    ("z0", "tf", "x1", "y1", "t_div", "phi0", "pitch0"), "spacecraft",
    train=lambda key, n, r: sample_diverts_3d(key, np.arange(n), r),
    grid=_divert_grid, heldout=lambda r, train=None: divert3d_grid(r),
    robust=_divert_robust, from_columns=_divert_columns, plot=_divert_plot))
