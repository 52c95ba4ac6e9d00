"""Identify the helicopter model from flight logs (docs/model.md section 12), or synthesise a log.

    python -m tuning.identify LOG.csv [LOG2.csv ...] --out heli.json [--free NAMES]
                              [--json report.json] [--plot fit.png] [--params PRIOR.json]
                              [--sigma Z PHI Y]
    python -m tuning.identify --synthesize OUT.csv [--seconds 60] [--rate 50] [--seed 0]
                              [--params P.json] [--noise-z 0.02] [--noise-phi 0.002]
                              [--noise-y 0.02] [--theta0] [--jitter 0]

The fit (`jaxemu.identify`) starts from the prior (--params, default the paper's constants),
writes the params file (docs/model.md section 12: params, std, free, correlation, fit, logs, plus the
identifiability report) and prints the estimates and the identifiability report. When a
channel's residual RMS exceeds twice its --sigma, the model misfits the logs (an effect it
lacks): a "WARNING: model misfit" line says so, and the params file and the JSON report
record it ("misfit", "noise_ratio"); its sigmas are then not an uncertainty to trust.
A bad log, a non-positive or non-finite --sigma, or an output path that cannot be written
(checked before any work) exits 2 with a one-line "error: ..." naming the file and row or
the option, and nothing is written.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

import jaxemu as je
from jaxemu.io.flightlog import FlightLogError, read_log, write_log
from jaxemu.analysis.identification import DEFAULT_FREE, identify
from jaxemu.core.jsonio import check_output_paths, json_number, png_path, write_all
from jaxemu.io.paramsfile import ParamsFileError, load_params_file, params_to_json

__all__ = ["main", "report_text", "report_json", "misfit_line"]


def misfit_line(r) -> str | None:
    """The warning line of a fit whose residuals exceed the noise (None: no misfit)."""
    if not r.misfit:
        return None
    bad = ", ".join(f"{k} {v:.2f} x" for k, v in r.noise_ratio.items()
                    if v > r.misfit_factor)
    return (f"WARNING: model misfit: residual RMS / noise sigma {bad} (above "
            f"{r.misfit_factor:g} x): the model lacks something these logs hold; the "
            f"estimates and their sigmas are not to be trusted")


def report_json(r, params0) -> dict:
    """The identifiability report and the estimates (JSON)."""
    return {
        "estimates": {n: {"prior": float(getattr(params0, n)),
                          "value": float(getattr(r.params, n)), "std": r.std[n]}
                      for n in r.free},
        "identifiability": {
            "threshold_relative_std": 0.5,
            "singular_values": [float(v) for v in r.singular_values],
            "relative_std": [json_number(v) for v in r.relative_std_of_direction],
            "identifiable": [bool(v) for v in r.identifiable],
            "directions": {"names": list(r.free),
                           "rows": np.asarray(r.directions, float).round(6).tolist()}},
        "fit": r.fit, "residual_sigma": r.residual_sigma, "steps": r.steps,
        "seconds": r.seconds, "converged": bool(r.converged), "misfit": bool(r.misfit),
        "noise_ratio": {k: float(v) for k, v in r.noise_ratio.items()},
        "residual_acf1": {k: float(v) for k, v in r.residual_acf1.items()},
        "misfit_factor": float(r.misfit_factor)}


def report_text(r, params0) -> str:
    lines = [f"{'constant':>9} {'prior':>11} {'estimate':>11} {'1-sigma':>10} {'sigma %':>8}"]
    for n in r.free:
        v, s = float(getattr(r.params, n)), r.std[n]
        lines.append(f"{n:>9} {float(getattr(params0, n)):>11.5g} {v:>11.5g} {s:>10.3g} "
                     f"{100 * s / abs(v):>8.2f}")
    lines.append("identifiability: singular values of the scaled, state-reduced Jacobian "
                 "(a direction is identifiable when its relative 1-sigma <= 0.5)")
    for sv, rel, ok, row in zip(r.singular_values, r.relative_std_of_direction, r.identifiable,
                                r.directions):
        big = np.argsort(-np.abs(row))[:3]
        combo = " ".join(f"{row[i]:+.2f} {r.free[i]}" for i in big if abs(row[i]) > 0.05)
        lines.append(f"  {sv:>10.3g}  rel. sigma {rel:>9.3g}  "
                     f"{'identifiable' if ok else 'NOT identifiable: held at the prior'}"
                     f"   ({combo})")
    f = r.fit
    lines.append("fit residual RMS: " + ", ".join(f"{k[4:]} {v:.4g}" for k, v in f.items()
                                                  if k.startswith("rms_"))
                 + f" over {f['n_samples']} samples; residual sigma {r.residual_sigma:.3f} "
                 f"(1: the assumed noise); {r.steps} solver steps, {r.seconds:.1f} s")
    warn = misfit_line(r)
    if warn:
        lines.append(warn)
    corr = {k: v for k, v in r.residual_acf1.items() if v > 0.5}
    if corr and not r.misfit:
        lines.append("NOTE: correlated residuals (lag-1 autocorrelation " + ", ".join(
            f"{k} {v:.2f}" for k, v in corr.items()) + "): an unmodelled dynamic the fit "
            "absorbs, or coloured sensor noise; the sigmas may be optimistic")
    if not r.converged:
        lines.append(f"WARNING: the solver did not converge in {r.steps} steps: the estimates "
                     f"are where it stopped")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tuning.identify",
                                 description="Identify the helicopter model from flight logs "
                                             "(docs/model.md section 12), or synthesise a log.")
    ap.add_argument("logs", nargs="*", help="flight log CSV files")
    ap.add_argument("--out", help="params file to write (docs/model.md section 12)")
    ap.add_argument("--free", help=f"comma-separated free constants (default: "
                                    f"{','.join(DEFAULT_FREE)})")
    ap.add_argument("--json", dest="json_out", help="write the report here")
    ap.add_argument("--plot", help="figure of the fit: measured against model, residuals")
    ap.add_argument("--params", help="params file: the prior (identify) or the helicopter "
                                     "flown (--synthesize); default: the paper's constants")
    ap.add_argument("--sigma", type=float, nargs=3, metavar=("Z", "PHI", "Y"),
                    default=(0.02, 0.002, 0.02),
                    help="noise sigmas of the measurements [m, rad, m] (theta0 uses PHI's)")
    ap.add_argument("--segment", type=float, default=5.0, help="shooting segment [s]")
    ap.add_argument("--synthesize", metavar="OUT.csv", help="write a synthetic flight log")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=50.0, help="log rate [Hz]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise-z", type=float, default=0.02)
    ap.add_argument("--noise-phi", type=float, default=0.002)
    ap.add_argument("--noise-y", type=float, default=0.02)
    ap.add_argument("--theta0", action="store_true", help="also log the collective pitch")
    ap.add_argument("--jitter", type=float, default=0.0,
                    help="non-uniform time base: each time moves by up to JITTER/rate")
    a = ap.parse_args(argv)
    try:
        check_output_paths(out=a.out, json=a.json_out, plot=a.plot and png_path(a.plot),
                           synthesize=a.synthesize)
        for name, v in zip(("Z", "PHI", "Y"), a.sigma):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"--sigma {name} must be positive and finite, got {v!r}")
        if not (math.isfinite(a.segment) and a.segment > 0):
            raise ValueError(f"--segment must be positive and finite, got {a.segment!r}")
        params0 = load_params_file(a.params)["params"] if a.params else je.paper_params()
        if a.synthesize:
            return _synthesize(a, params0)
        if not a.logs or not a.out:
            raise ValueError("identification needs LOG files and --out PARAMS.json")
        free = tuple(x.strip() for x in a.free.split(",")) if a.free else DEFAULT_FREE
        bad = [n for n in free if n not in je.core.params.FIELDS]
        if bad:
            raise ValueError(f"--free: unknown constants {bad}")
        logs = [read_log(p) for p in a.logs]
    except (FlightLogError, ParamsFileError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    sig = (*a.sigma, a.sigma[1])
    r = identify(logs, params0, free, sigma=sig, segment=a.segment)
    print(report_text(r, params0))
    rep = report_json(r, params0)
    pf = {"params": params_to_json(r.params), "std": r.std, "free": list(r.free),
          "correlation": np.asarray(r.correlation, float).round(12).tolist(), "fit": r.fit,
          "logs": list(a.logs), "identifiability": rep["identifiability"],
          "misfit": rep["misfit"], "noise_ratio": rep["noise_ratio"]}
    dump = lambda d: (lambda f: json.dump(d, f, indent=1, allow_nan=False))
    # the params file and the report: both or neither
    write_all([(a.out, dump(pf), False)] + ([(a.json_out, dump(rep), False)]
                                             if a.json_out else []))
    print("wrote", a.out)
    if a.json_out:
        print("wrote", a.json_out)
    if a.plot:
        from jaxemu.io.plots import plot_identification
        print("wrote", plot_identification(r.predictions, a.plot,
                                           f"identification fit: {', '.join(os.path.basename(p) for p in a.logs)}"))
    return 0


def _synthesize(a, params0) -> int:
    """--synthesize: a synthetic flight log (docs/model.md section 12) of `params0`'s helicopter
    (ValueError on a bad argument, before anything is written)."""
    if a.logs or a.out:
        raise ValueError("--synthesize writes a log: give no LOG files and no --out")
    for k in ("seconds", "rate"):
        if not getattr(a, k) > 0:
            raise ValueError(f"--{k} must be > 0")
    for k in ("noise_z", "noise_phi", "noise_y"):
        if not getattr(a, k) >= 0:
            raise ValueError(f"--{k.replace('_', '-')} must be >= 0")
    import jax
    from jaxemu.analysis.excitation import synthesize_flight
    log = synthesize_flight(params0, seconds=a.seconds, rate=a.rate,
                            key=jax.random.PRNGKey(a.seed), noise_z=a.noise_z,
                            noise_phi=a.noise_phi, noise_y=a.noise_y, theta0=a.theta0,
                            jitter=a.jitter)
    write_log(a.synthesize, log)
    print(f"wrote {a.synthesize}: {len(log.t)} samples over {a.seconds:g} s at "
          f"{a.rate:g} Hz{' with theta0' if a.theta0 else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
