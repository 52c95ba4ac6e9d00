"""The position / attitude compromise of `track="position"`: max |e_y| against max |e_phi| over
a set of divert landings, for a sweep of the track weight (1 = position, 0 = attitude).

    python -m tuning.tradeoff GAINS.json [--weights 0 0.25 0.5 0.75 1] [--plot tradeoff.png]
                              [--json tradeoff.json]

GAINS is a gains file tuned with --track position (its options, lateral gains included, are
used; only track_weight changes). The landings are the default held-out divert grid of
`tuning.batches.heldout_diverts` over the file's divert ranges. The weight is a numeric leaf
of the loop: one compile serves the whole sweep.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

import jaxemu as je
from jaxemu.io.gainsfile import GainsFileError, load_gains_file
from jaxemu.core.jsonio import check_output_paths, png_path, write_json_atomic

from .batches import heldout_diverts
from .evaluate import evaluate_cases

__all__ = ["sweep", "main"]


def sweep(gains, options: dict, landings, weights, params=None) -> dict:
    """{"weights", "max_ey", "max_ephi", "max_ez", "diverged"}: the worst over `landings` per
    weight, each weight's errors `tuning.evaluate.evaluate_cases`' (the weight is a numeric
    option, a leaf: one compiled program serves every weight and `evaluate` of the file)."""
    out = {"weights": [], "max_ey": [], "max_ephi": [], "max_ez": [], "diverged": []}
    for w in weights:
        res = evaluate_cases(gains, landings, mode="feedback",
                             options={**options, "track_weight": float(w)}, params=params)
        ok = ~res["diverged"]
        out["weights"].append(float(w))
        for k in ("max_ey", "max_ephi", "max_ez"):
            out[k].append(float(np.max(np.where(ok, res[k], 0.0))))
        out["diverged"].append(int(np.sum(~ok)))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tuning.tradeoff", description=__doc__.split(
        "\n\n")[0])
    ap.add_argument("gains", help="gains file tuned with --track position")
    ap.add_argument("--weights", type=float, nargs="+", default=[0.0, 0.25, 0.5, 0.75, 1.0])
    ap.add_argument("--plot", help="write the trade-off figure here (PNG)")
    ap.add_argument("--json", dest="json_out", help="write the sweep here")
    a = ap.parse_args(argv)
    try:
        check_output_paths(json=a.json_out, plot=a.plot and png_path(a.plot))
        gf = load_gains_file(a.gains)
        if gf["dims"] != 2:
            raise ValueError(f"{a.gains} is a 3-D gains file: the trade-off is planar")
        opts = dict(gf["options"])
        if gf["mode"] != "feedback" or opts.get("track") != "position":
            raise ValueError(f"{a.gains} was not tuned with --mode feedback --track position")
        if not all(np.isfinite(a.weights)) or min(a.weights) < 0 or max(a.weights) > 1:
            raise ValueError(f"--weights must lie in [0, 1], got {a.weights}")
        scen = gf.get("scenario") or {}
        ranges = (je.DivertRanges.from_dict(scen["ranges"]) if scen.get("kind") == "divert"
                  else je.DivertRanges())
    except (GainsFileError, ValueError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    landings = heldout_diverts(ranges)
    res = sweep(gf["gains"], opts, landings, a.weights)
    print(f"{len(landings.tf)} held-out divert landings, {a.gains}")
    print(f"{'weight':>7} {'max|e_y| m':>11} {'max|e_phi| rad':>15} {'max|e_z| m':>11} diverged")
    for i, w in enumerate(res["weights"]):
        print(f"{w:>7.2f} {res['max_ey'][i]:>11.4g} {res['max_ephi'][i]:>15.4g} "
              f"{res['max_ez'][i]:>11.4g} {res['diverged'][i]:>8d}")
    if a.json_out:
        write_json_atomic(a.json_out, {"gains_file": a.gains, **res})
        print("wrote", a.json_out)
    if a.plot:
        from jaxemu.io.plots import plot_tradeoff
        print("wrote", plot_tradeoff(res["weights"], res["max_ey"], res["max_ephi"], a.plot,
                                     f"position/attitude compromise, {len(landings.tf)} "
                                     f"held-out diverts ({a.gains})"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
