"""Errors of a gains file on a set of trajectories.

    python -m tuning.evaluate FILE [--cases CSV] [--json OUT]

FILE's mode and options are honoured. CSV has columns z0,phi0,tf (one trajectory a row); the
default is the held-out grid of FILE's training ranges (cell centres, never a training point).
"""
from __future__ import annotations

import argparse
import sys

import math

import jax
import numpy as np

import jaxemu as je

from jaxemu.gainsfile import GainsFileError, read_gains_file
from jaxemu.jsonio import write_json_atomic
from jaxemu.options import OPTIONS

from .batches import Ranges, as_arrays, default_ranges, heldout_batch, read_cases

__all__ = ["evaluate_cases", "summarise", "main"]

CASE_KEYS = ("max_ez", "rms_ez", "max_ephi", "rms_ephi", "max_ey", "max_roll_h")


def evaluate_cases(gains: je.Gains, cases: je.Trajectory, *, mode: str, options: dict,
                   params: je.Params | None = None, chunk: int = 512) -> dict:
    """Per-case errors as NumPy arrays (keys CASE_KEYS + "diverged"), in the order of `cases`."""
    params = je.paper_params() if params is None else params
    opts = {**OPTIONS, **options}
    n = je.n_steps_for(cases.tf, opts["dt"])

    @jax.jit
    def run(tr):
        e = jax.vmap(lambda t: je.simulate(t, gains, params, mode=mode, n_steps=n,
                                           observer=je.SaveMetrics(), **opts))(tr)
        return {**{k: getattr(e, k) for k in CASE_KEYS}, "diverged": e.diverged}

    z0, phi0, tf = as_arrays(cases)
    parts = []
    for i in range(0, len(z0), chunk):
        parts.append(run(je.landing_trajectory(z0[i:i + chunk], phi0[i:i + chunk],
                                               tf[i:i + chunk])))
    out = {k: np.concatenate([np.asarray(p[k]) for p in parts]) for k in parts[0]}
    out.update(z0=z0, phi0=phi0, tf=tf)
    return out


def _num(x):
    """A JSON number, or null for a non-finite value (a diverged run)."""
    x = float(x)
    return x if math.isfinite(x) else None


def summarise(res: dict) -> dict:
    """Worst case and RMS over all cases (RMS of the per-case RMS, i.e. over all samples of
    equally long cases), plus the count of diverged runs."""
    ok = ~res["diverged"]
    s = {"n": int(len(res["max_ez"])), "diverged": int((~ok).sum())}
    for k in CASE_KEYS:
        v = res[k][ok] if ok.any() else res[k]
        s[k] = float(np.max(v)) if k.startswith("max") else float(np.sqrt(np.mean(v**2)))
    return s


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tuning.evaluate",
                                 description="Errors of a gains file on a set of trajectories.")
    ap.add_argument("file", help="gains file written by python -m tuning.tune")
    ap.add_argument("--cases", help="CSV with columns z0,phi0,tf (default: held-out grid)")
    ap.add_argument("--json", dest="json_out", help="write per-case results and a summary here")
    ap.add_argument("--float64", action="store_true", help="run in double precision")
    args = ap.parse_args(argv)
    if args.float64:
        jax.config.update("jax_enable_x64", True)
    try:
        gf = read_gains_file(args.file)
        if args.cases:
            cases = read_cases(args.cases)
        else:
            cfg = gf.get("config", {})
            ranges = (Ranges.from_dict(cfg["ranges"]) if "ranges" in cfg
                      else default_ranges(gf["mode"]))
            cases = heldout_batch(ranges)
    except (GainsFileError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    res = evaluate_cases(gf["gains"], cases, mode=gf["mode"], options=gf["options"])
    summ = summarise(res)
    print(f"{args.file}: mode {gf['mode']}, options {gf['options'] or '{}'}, {summ['n']} cases")
    print("  max|e_z| {max_ez:.4g} m   rms e_z {rms_ez:.4g} m   max|e_phi| {max_ephi:.4g} rad"
          "   rms e_phi {rms_ephi:.4g} rad   max|e_y| {max_ey:.4g} m   diverged {diverged}"
          .format(**summ))
    if args.json_out:
        cases_out = [{"z0": float(res["z0"][i]), "phi0": float(res["phi0"][i]),
                      "tf": float(res["tf"][i]),
                      **{k: _num(res[k][i]) for k in CASE_KEYS},
                      "diverged": bool(res["diverged"][i])} for i in range(summ["n"])]
        write_json_atomic(args.json_out, {"cases": cases_out, "summary": summ})
    return 0


if __name__ == "__main__":
    sys.exit(main())
