"""Flight logs of the helicopter (docs/model.md section 12): one CSV per flight segment.

Columns: t [s] (strictly increasing, any spacing), delta_coll, delta_roll [rad] (the sticks
applied, held from their sample time to the next), z [m, positive down], phi [rad], y [m],
optional theta0 [rad]. An empty cell in a measured column is a missing sample. Reading is
strict: a missing required column, a row with fewer or more cells than the header (as a file
cut short leaves: not read as missing samples), a non-monotone t, a non-finite stick, a
non-numeric measured value or fewer than two rows is a `FlightLogError` naming the file and
the row (row 1 is the first data row).
"""
from __future__ import annotations

import csv
import math
import os
import tempfile
from typing import Any, NamedTuple

import numpy as np

__all__ = ["FlightLog", "FlightLogError", "read_log", "write_log", "REQUIRED", "MEASURED"]

REQUIRED = ("t", "delta_coll", "delta_roll", "z", "phi", "y")
MEASURED = ("z", "phi", "y", "theta0")


class FlightLogError(ValueError):
    """A flight log that cannot be used, with the file and row."""


class FlightLog(NamedTuple):
    """One flight segment as float64 arrays of its N samples (NaN: missing)."""
    t: Any
    coll: Any
    roll: Any
    z: Any
    phi: Any
    y: Any
    theta0: Any          # all NaN when the log has no theta0 column
    name: str = ""

    @property
    def has_theta0(self) -> bool:
        return bool(np.any(np.isfinite(self.theta0)))


def read_log(path: str) -> FlightLog:
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            rows = list(reader)
            header = reader.fieldnames or []
    except OSError as e:
        raise FlightLogError(f"cannot read flight log {path!r}: {e.strerror}") from None
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise FlightLogError(f"{path}: missing required column(s) {missing} (the header has "
                             f"{header})")
    if len(rows) < 2:
        raise FlightLogError(f"{path}: needs at least two rows, has {len(rows)}")
    cols = {c: np.full(len(rows), np.nan) for c in REQUIRED + ("theta0",)}
    for i, row in enumerate(rows, start=1):
        # csv.DictReader puts a longer row's extra cells under None and fills a shorter
        # row's missing cells with None (an empty cell is "", never None)
        extra = row.get(None) or []
        short = sum(1 for c in header if row.get(c) is None)
        if extra or short:
            cells = len(header) + len(extra) - short
            raise FlightLogError(f"{path}: row {i}: has {cells} cells, the header has "
                                 f"{len(header)} (a row cut short or with extra cells)")
        for c in ("t", "delta_coll", "delta_roll"):
            try:
                v = float(row[c])
            except (TypeError, ValueError):
                raise FlightLogError(f"{path}: row {i}: {c} = {row[c]!r} is not a number"
                                     ) from None
            if not math.isfinite(v):
                raise FlightLogError(f"{path}: row {i}: {c} = {row[c]!r} is not finite")
            cols[c][i - 1] = v
        for c in MEASURED:
            cell = (row.get(c) or "").strip()
            if not cell:
                continue                                    # a missing sample
            try:
                v = float(cell)
            except ValueError:
                raise FlightLogError(f"{path}: row {i}: {c} = {cell!r} is not a number "
                                     f"(leave the cell empty for a missing sample)") from None
            if not math.isfinite(v):
                raise FlightLogError(f"{path}: row {i}: {c} = {cell!r} is not finite")
            cols[c][i - 1] = v
    t = cols["t"]
    bad = np.where(np.diff(t) <= 0)[0]
    if bad.size:
        i = int(bad[0]) + 2
        raise FlightLogError(f"{path}: row {i}: t = {t[i - 1]} does not increase (row {i - 1} "
                             f"has t = {t[i - 2]})")
    return FlightLog(t, cols["delta_coll"], cols["delta_roll"], cols["z"], cols["phi"],
                     cols["y"], cols["theta0"], os.path.basename(path))


def write_log(path: str, log: FlightLog) -> None:
    """Write a log atomically; NaN measured values become empty cells; theta0 only if any."""
    cols = list(REQUIRED) + (["theta0"] if log.has_theta0 else [])
    src = {"t": log.t, "delta_coll": log.coll, "delta_roll": log.roll, "z": log.z,
           "phi": log.phi, "y": log.y, "theta0": log.theta0}
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".csv", dir=d)
    with os.fdopen(fd, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for k in range(len(log.t)):
            w.writerow(["" if not np.isfinite(src[c][k]) else repr(float(src[c][k]))
                        for c in cols])
    os.replace(tmp, path)
