"""Batches of landing trajectories for tuning over `jaxemu.Ranges`, feasible ones only
(`jaxemu.feasible`: 6 |z0| / tf^2 <= amax), and the cases file of the evaluator.
"""
from __future__ import annotations

import csv

import jax
import numpy as np

import jaxemu as je
from jaxemu.scenarios.landing import Ranges, feasible

__all__ = ["Ranges", "default_ranges", "feasible", "random_batch", "grid_batch",
           "heldout_batch", "read_cases", "as_arrays", "divert_batch", "heldout_diverts"]


def default_ranges(mode: str) -> Ranges:
    """`feedback`: z0 in [-300, -30] m, phi0 in [-pi/5, pi/5], tf in [8, 20] s. `paper` and
    `literal` (the paper's setting): tf = 10 s, z0 in [-200, -50] m."""
    je.emulation.laws.check_mode(mode)
    if mode == "feedback":
        return Ranges()
    return Ranges(z0=(-200.0, -50.0), tf=(10.0, 10.0))


def _traj(z0, phi0, tf) -> je.Trajectory:
    return je.landing_trajectory(np.asarray(z0, float), np.asarray(phi0, float),
                                 np.asarray(tf, float))


def as_arrays(traj: je.Trajectory):
    """(z0, phi0, tf) of a batch as float64 NumPy arrays."""
    return tuple(np.asarray(getattr(traj, k), float).reshape(-1) for k in ("z0", "phi0", "tf"))


def random_batch(key, n: int, ranges: Ranges) -> je.Trajectory:
    """`n` feasible trajectories drawn uniformly from `ranges` with the explicit `key`
    (rejection sampling; deterministic for a given key)."""
    if n < 1:
        raise ValueError(f"batch size must be >= 1, got {n}")
    out = [np.zeros(0)] * 3
    for _ in range(50):
        if out[0].size >= n:
            break
        key, sub = jax.random.split(key)
        u = np.asarray(jax.random.uniform(sub, (3, 4 * n), dtype=np.float32), float)
        draw = [lo + (hi - lo) * ui for (lo, hi), ui in zip((ranges.z0, ranges.phi0, ranges.tf), u)]
        ok = feasible(draw[0], draw[2], ranges.amax)
        out = [np.concatenate([o, d[ok]]) for o, d in zip(out, draw)]
    if out[0].size < n:
        raise ValueError(f"too few feasible trajectories (6|z0|/tf^2 <= {ranges.amax}) in {ranges}")
    return _traj(*(o[:n] for o in out))


def grid_batch(ranges: Ranges, shape=(6, 5, 4), midpoints: bool = False) -> je.Trajectory:
    """A regular grid over `ranges` (feasible points only). `midpoints=True` takes the cell
    centres instead of the nodes, so it never coincides with a node grid of the same shape."""
    axes = []
    for (lo, hi), k in zip((ranges.z0, ranges.phi0, ranges.tf), shape):
        if hi == lo or k == 1:
            axes.append(np.array([(lo + hi) / 2 if k == 1 else lo]))
        elif midpoints:
            edges = np.linspace(lo, hi, k + 1)
            axes.append((edges[:-1] + edges[1:]) / 2)
        else:
            axes.append(np.linspace(lo, hi, k))
    Z, P, T = (a.ravel() for a in np.meshgrid(*axes, indexing="ij"))
    ok = feasible(Z, T, ranges.amax)
    if not ok.any():
        raise ValueError(f"no feasible trajectory on the grid over {ranges}")
    return _traj(Z[ok], P[ok], T[ok])


def heldout_batch(ranges: Ranges, train: je.Trajectory | None = None,
                  shape=(7, 6, 5)) -> je.Trajectory:
    """The default held-out set: cell centres of a grid over `ranges`, minus any point that is
    also in `train` (to 1e-9)."""
    held = grid_batch(ranges, shape, midpoints=True)
    if train is None:
        return held
    H, T = np.stack(as_arrays(held), 1), np.stack(as_arrays(train), 1)
    clash = np.any(np.all(np.abs(H[:, None, :] - T[None, :, :]) < 1e-9, axis=-1), axis=1)
    return _traj(*(H[~clash].T))


CASE_COLUMNS = ("z0", "phi0", "tf")


def read_cases(path: str, amax: float = Ranges.amax, columns=CASE_COLUMNS, build=None):
    """Trajectories from a CSV with header z0,phi0,tf (other columns ignored), one a row. A
    row with fewer or more cells than the header, a non-numeric or non-finite value, z0 >= 0
    (at or below the ground), tf <= 0 or an infeasible landing (6 |z0| / tf^2 > amax, the
    rule tuning ranges obey) is a ValueError naming the file, the row (1 = the first data
    row) and the column. `columns` / `build(*columns)`: another case layout (3-D:
    z0,phi0,pitch0,tf and `landing_trajectory_3d`)."""
    build = _traj if build is None else build
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as e:
        raise ValueError(f"cannot read cases file {path!r}: {e.strerror}") from None
    header = [h.strip() for h in rows[0]] if rows else []
    missing = [c for c in columns if c not in header]
    if missing or len(rows) < 2:
        raise ValueError(f"cases file {path!r} needs a header with columns {','.join(columns)} "
                         "and at least one row" + (f"; missing {missing}" if rows else ""))
    vals = []
    for i, row in enumerate(rows[1:], start=1):
        if len(row) != len(header):
            raise ValueError(f"{path}: row {i} has {len(row)} cells, the header {len(header)}")
        v = {}
        for c in columns:
            cell = row[header.index(c)]
            try:
                v[c] = float(cell)
            except ValueError:
                raise ValueError(f"{path}: row {i}: {c} = {cell!r} is not a number") from None
            if not np.isfinite(v[c]):
                raise ValueError(f"{path}: row {i}: {c} = {cell!r} is not finite")
        if not (v["z0"] < 0 and v["tf"] > 0):
            raise ValueError(f"{path}: row {i}: needs z0 < 0 (above the ground) and tf > 0, "
                             f"got z0 {v['z0']} m, tf {v['tf']} s")
        if not feasible(v["z0"], v["tf"], amax):
            raise ValueError(f"{path}: row {i}: infeasible: 6|z0|/tf^2 = "
                             f"{6 * abs(v['z0']) / v['tf'] ** 2:.4g} m/s^2 > amax = {amax}")
        vals.append([v[c] for c in columns])
    return build(*np.array(vals).T)


def divert_batch(key, n: int, ranges) -> "je.DivertLanding":
    """`n` divert landings drawn from `ranges` (`jaxemu.scenarios.divert.sample_diverts`), all
    feasible, deterministic for a given key."""
    from jaxemu.scenarios.divert import sample_diverts
    if n < 1:
        raise ValueError(f"batch size must be >= 1, got {n}")
    return sample_diverts(key, np.arange(n), ranges)


def heldout_diverts(ranges, shape=(4, 4, 3, 4)) -> "je.DivertLanding":
    """The default held-out divert set: cell centres of a grid over `ranges`."""
    from jaxemu.scenarios.divert import divert_grid
    return divert_grid(ranges, shape)
