"""The collective catch-up's horizon swept on a planar gains file (docs/bound.md):

    python -m benchmarks.catchup GAINS [--n 0 2 3 5 8 10] [--limit K]

For each catch_up N (0: none), float64 `simulate` of the file's gains and options (its own
catch_up replaced) on the steepest default landing (z0 -165 m, phi0 -0.105 rad, tf 9.2 s),
paper trial 2 (-75 m, 0.628 rad, 10 s) and the tuner's held-out set of the file's mode
(`tuning.batches.heldout_batch(default_ranges(mode))`, the feasible cell centres, 6|z0|/tf^2 <=
12 m/s^2; `--limit K`: the first K of them): a table of max|e_z| [m] (held-out: worst and
mean).
"""
from __future__ import annotations

import argparse
import sys


def sweep(path: str, ns, limit=None) -> list:
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    import jaxemu as je
    from jaxemu.io.gainsfile import load_gains_file
    from tuning.batches import default_ranges, heldout_batch
    f = load_gains_file(path)
    opts = {k: v for k, v in f["options"].items() if k != "catch_up"}
    held = heldout_batch(default_ranges(f["mode"]))
    z0, phi0, tf = (np.asarray(a, float) for a in (held.z0, held.phi0, held.tf))
    keep = np.nonzero(6 * np.abs(z0) / tf**2 <= 12)[0][:limit]
    cases = [(-165.0, -0.105, 9.2), (-75.0, 0.628, 10.0)] + [(z0[i], phi0[i], tf[i]) for i in keep]
    p, rows = je.paper_params(), []
    for n in ns:
        ez = [float(je.tracking_errors(je.simulate(je.landing_trajectory(*c), f["gains"], p,
                                                   mode=f["mode"], catch_up=n, **opts)).max_ez)
              for c in cases]
        rows.append({"catch_up": n, "worst_landing": ez[0], "trial2": ez[1],
                     "heldout_max": max(ez[2:]), "heldout_mean": float(np.mean(ez[2:])),
                     "heldout_n": len(ez) - 2})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.catchup",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("gains", help="a planar gains file (tuning.tune --out)")
    ap.add_argument("--n", type=int, nargs="+", default=[0, 2, 3, 5, 8, 10],
                    help="catch-up horizons N to fly (0: none)")
    ap.add_argument("--limit", type=int, default=None, help="only the first K held-out cases")
    a = ap.parse_args(argv)
    if a.limit is not None and a.limit < 1:
        ap.error("--limit must be >= 1")
    try:
        from jaxemu.io.gainsfile import load_gains_file
        gf = load_gains_file(a.gains)
        if gf.get("dims", 2) != 2:
            ap.error(f"{a.gains} is a {gf['dims']}-D gains file: the sweep is planar")
        kind = (gf.get("scenario") or {}).get("kind", "landing")
        if kind != "landing":
            ap.error(f"{a.gains} was tuned on {kind} scenarios: the sweep flies landings")
        from jaxemu.core.options import check_catch_up
        for n in a.n:
            check_catch_up(n)
    except (OSError, ValueError) as e:
        ap.error(str(e))
    print(f"{'N':>4} {'worst landing m':>16} {'trial 2 m':>10} {'held-out max m':>15} "
          f"{'mean m':>8}")
    for r in sweep(a.gains, a.n, a.limit):
        print(f"{r['catch_up']:>4} {r['worst_landing']:>16.4f} {r['trial2']:>10.4f} "
              f"{r['heldout_max']:>15.4f} {r['heldout_mean']:>8.4f}   ({r['heldout_n']} held-out)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
