"""Evaluation CSVs of 3-D scenarios (docs/3d.md): random feasible 3-D landings of the default
ranges, or the 3-D divert grids of the default `DivertRanges3D`:

    python -m benchmarks.cases3d [--n 200] [--seed 123] --out FILE.csv
    python -m benchmarks.cases3d --diverts {edges,heldout} --out FILE.csv
    python -m benchmarks.cases3d --paper [--n 200] [--seed 123] --out FILE.csv

Landings: z0 ~ U(-300, -30) m, phi0, pitch0 ~ U(-pi/5, pi/5) rad, tf ~ U(8, 20) s (NumPy's
default_rng(seed), drawn in that order), kept when 6|z0|/tf^2 <= 12 m/s^2, until n are kept;
header z0,phi0,pitch0,tf for `python -m tuning.evaluate GAINS --cases FILE`. Diverts: the
tuner's edge-to-edge grid (`divert3d_grid(r, edges=True)`: the envelope's edges in it) or its
held-out cell centres (`divert3d_grid(r)`), header z0,tf,x1,y1,t_div for `--scenarios FILE`.
`--paper`: planar landings of the paper's setting (docs/learned.md), z0 ~ U(-200, -50) m then
phi0 ~ U(-0.6, 0.6) rad, n of each drawn as arrays in that order, tf = 10 s, header z0,phi0,tf.
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np


def draw(n: int, seed: int) -> list:
    r = np.random.default_rng(seed)
    rows = []
    while len(rows) < n:
        z0, phi0 = r.uniform(-300, -30), r.uniform(-math.pi / 5, math.pi / 5)
        pitch0, tf = r.uniform(-math.pi / 5, math.pi / 5), r.uniform(8, 20)
        if 6 * abs(z0) / tf**2 <= 12:
            rows.append((z0, phi0, pitch0, tf))
    return rows


def draw_paper(n: int, seed: int) -> list:
    r = np.random.default_rng(seed)
    z0, phi0 = r.uniform(-200, -50, n), r.uniform(-0.6, 0.6, n)
    return list(zip(z0, phi0))


DIVERT_COLUMNS = ("z0", "tf", "x1", "y1", "t_div")


def write_diverts(path: str, edges: bool) -> int:
    from jaxemu.scenarios.divert3d import DivertRanges3D, divert3d_grid
    g = divert3d_grid(DivertRanges3D(), edges=edges)
    cols = {c: np.asarray(getattr(g, c), float).ravel() for c in DIVERT_COLUMNS}
    with open(path, "w") as f:
        f.write(",".join(DIVERT_COLUMNS) + "\n")
        for i in range(cols["tf"].size):
            f.write(",".join(repr(float(cols[c][i])) for c in DIVERT_COLUMNS) + "\n")
    print(f"wrote {path} ({cols['tf'].size} diverts, {'edge' if edges else 'held-out'} grid)")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.cases3d",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=200, help="landings")
    ap.add_argument("--seed", type=int, default=123, help="NumPy seed")
    ap.add_argument("--diverts", choices=("edges", "heldout"),
                    help="write a 3-D divert grid instead of random landings")
    ap.add_argument("--paper", action="store_true",
                    help="planar paper-setting landings (z0, phi0, tf = 10 s) instead")
    ap.add_argument("--out", required=True, help="CSV to write")
    a = ap.parse_args(argv)
    if a.n < 1:
        ap.error("--n must be >= 1")
    if a.diverts and a.paper:
        ap.error("--paper and --diverts are two different files: give one")
    if a.diverts:
        return write_diverts(a.out, a.diverts == "edges")
    if a.paper:
        with open(a.out, "w") as f:
            f.write("z0,phi0,tf\n")
            f.writelines(f"{z:.6f},{p:.6f},10\n" for z, p in draw_paper(a.n, a.seed))
        print(f"wrote {a.out} ({a.n} paper-setting landings)")
        return 0
    with open(a.out, "w") as f:
        f.write("z0,phi0,pitch0,tf\n")
        f.writelines(f"{z:.6f},{p:.6f},{q:.6f},{t:.6f}\n" for z, p, q, t in draw(a.n, a.seed))
    print(f"wrote {a.out} ({a.n} landings)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
