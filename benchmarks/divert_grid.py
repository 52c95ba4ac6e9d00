"""Landings and position emulation over a grid of divert landings (docs/divert.md's grid figures).

    python -m benchmarks.divert_grid [--smoke] [--shape 5 3 3 3] [--centres] [--gains FILE]

The grid is `jaxemu.scenarios.divert.divert_grid` over the default `DivertRanges` (tf x z0 x
t_div x y1): edge to edge by default (tf at both ends of its range, z0 at the ends of its
feasible part, peak descent at v_env where that binds, t_div = 0 and tf - 4 s, y1 at the lateral
rule's limit where that binds), cell centres with `--centres`. Each scenario is checked here
against docs/model.md section 11's rules written out (6|z0|/tf^2 <= 0.8 g_s, t_div >= 0,
tf - t_div >= 4 s, 6|y1|/(tf - t_div)^2 <= 3 m/s^2, peak descent 1.5|z0|/tf <= 8 m/s), then
flown with the built-in guidance and track="position" (feedback law, reference="spacecraft",
coupled inversion; default gains or those of a gains file) and landed by the section's criteria
(miss, height <= 0.5 m, speed <= 0.5 m/s at tf). Prints one line and writes
benchmarks/results/divert_grid[_smoke].json.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from .common import write_results


def _admissible(z0, tf, y1, t_div, g_s, v_env=8.0, tol=1e-6):
    """docs/model.md section 11's rules written out (relative slack `tol` for float32 edges)."""
    left = tf - t_div
    return ((6 * np.abs(z0) / tf**2 <= 0.8 * g_s * (1 + tol)) & (t_div >= -tol)
            & (left >= 4.0 * (1 - tol)) & (6 * np.abs(y1) / left**2 <= 3.0 * (1 + tol))
            & (1.5 * np.abs(z0) / tf <= v_env * (1 + tol)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.divert_grid",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="a 2x2x2x2 grid over tf 6-8 s")
    ap.add_argument("--shape", type=int, nargs=4, default=(5, 3, 3, 3),
                    metavar=("TF", "Z0", "T_DIV", "Y1"))
    ap.add_argument("--centres", action="store_true", help="cell centres, not edge to edge")
    ap.add_argument("--gains", help="a gains file (default: the default feedback gains)")
    a = ap.parse_args(argv)
    import jaxemu as je
    from jaxemu.scenarios.divert import DivertRanges, divert_grid, landing_report
    ranges = DivertRanges(z0=(-40.0, -10.0), tf=(6.0, 8.0)) if a.smoke else DivertRanges()
    shape = (2, 2, 2, 2) if a.smoke else tuple(a.shape)
    params = je.paper_params()
    gains, opts = je.default_gains("feedback"), {}
    if a.gains:
        from jaxemu.io.gainsfile import read_gains_file
        gf = read_gains_file(a.gains)
        gains, opts = gf["gains"], dict(gf["options"])
    opts.update(reference="spacecraft", inversion="coupled", track="position")
    ld = divert_grid(ranges, shape, edges=not a.centres)
    z0, tf, y1, t_div = (np.asarray(getattr(ld, k), float) for k in ("z0", "tf", "y1", "t_div"))
    ok = _admissible(z0, tf, y1, t_div, float(params.g_s))
    t0 = time.perf_counter()
    r = je.simulate(ld, gains, params, mode="feedback", **opts)
    n = np.round(tf / 0.01).astype(int)
    fin = je.SpacecraftState(*(np.asarray(x)[np.arange(len(n)), n] for x in r.spacecraft))
    rep = landing_report(fin, ld)
    e = je.tracking_errors(r)
    seconds = time.perf_counter() - t0
    landed = np.asarray(rep.landed)
    out = {"grid": "cell centres" if a.centres else "edge to edge", "shape": list(shape),
           "ranges": ranges.to_dict(), "gains": a.gains or "default feedback",
           "scenarios": int(len(n)), "admissible": int(ok.sum()), "landed": int(landed.sum()),
           "diverged": int(np.sum(np.asarray(r.diverged))),
           "max_miss_y": float(np.max(rep.miss_y)), "max_height": float(np.max(rep.height)),
           "max_touchdown_speed": float(np.max(rep.speed)),
           "max_ez": float(np.max(e.max_ez)), "max_ey": float(np.max(e.max_ey)),
           "max_ephi": float(np.max(e.max_ephi)),
           "tf": [float(tf.min()), float(tf.max())], "min_t_div": float(t_div.min()),
           "min_time_left": float((tf - t_div).min()),
           "max_peak_descent": float((1.5 * np.abs(z0) / tf).max()),
           "max_lateral_rule": float((6 * np.abs(y1) / (tf - t_div) ** 2).max()),
           "seconds": seconds}
    path = write_results("divert_grid", out, a.smoke)
    print(f"{out['grid']} {'x'.join(map(str, shape))} grid: {out['admissible']} of "
          f"{out['scenarios']} admissible (feasible, within v_env), {out['landed']} landed, "
          f"{out['diverged']} diverged; max miss {out['max_miss_y']:.3g} m, touchdown speed "
          f"{out['max_touchdown_speed']:.3g} m/s, max|e_z| {out['max_ez']:.3g} m, max|e_y| "
          f"{out['max_ey']:.3g} m; peak descent up to {out['max_peak_descent']:.3g} m/s, "
          f"tf {out['tf'][0]:g}-{out['tf'][1]:g} s, t_div from {out['min_t_div']:g} s, "
          f"tf - t_div from {out['min_time_left']:.3g} s ({seconds:.0f} s) -> {path}")
    return 0 if out["admissible"] == out["landed"] == out["scenarios"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
