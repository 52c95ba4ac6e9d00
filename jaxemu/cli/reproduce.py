"""Command line: `python -m jaxemu reproduce [--out DIR] [--float64] [--inversion I]
[--params P.json] [--dims 2|3]`.

Runs the paper's trials 1 (Eq. 13, 14) and 2 (Eq. 17) in all three stick laws with the default
gains, prints the error table and writes Figure 4/5-style PNGs. With `--dims 3` the trials fly
in three dimensions (docs/3d.md: each trial's height and roll, the nose pitched down by half the
roll) on all four sticks, and the figures show both crafts' flight paths and the errors channel
by channel.
"""
from __future__ import annotations

import argparse
import os
import sys

COLUMNS = ("max_ez", "rms_ez", "max_ephi", "rms_ephi", "max_ey", "max_guidance", "rms_guidance")
HEADER = ("mode", "trial", "max|e_z| m", "rms e_z m", "max|e_phi| rad", "rms e_phi rad",
          "max|e_y| m", "max|z_s-z_d| m", "rms z_s-z_d m", "diverged")


def reproduce(out: str, inversion: str = "linear", params=None) -> list[dict]:
    import jaxemu as je
    from jaxemu.io.plots import plot_rollout

    params = je.paper_params() if params is None else params
    rows = []
    for mode in je.MODES:
        for trial in (1, 2):
            r = je.simulate(je.paper_trial(trial), je.default_gains(mode), params, mode=mode,
                            inversion=inversion)
            e = je.tracking_errors(r)
            row = {"mode": mode, "trial": trial, **{k: float(getattr(e, k)) for k in COLUMNS},
                   "diverged": bool(r.diverged)}
            rows.append(row)
            z0 = {1: 150, 2: 75}[trial]
            title = (f"Trial {trial}: descent from {z0} m, mode '{mode}', default gains, "
                     f"{inversion} inversion (max |z_h - z_s| = {row['max_ez']:.2f} m)")
            plot_rollout(r, os.path.join(out, f"trial{trial}_{mode}.png"), title)
    return rows


COLUMNS_3D = ("max_ez", "max_ephi", "max_etheta", "max_epsi", "max_ehor", "max_guidance")
HEADER_3D = ("mode", "trial", "max|e_z| m", "max|e_phi| rad", "max|e_theta| rad",
             "max|e_psi| rad", "max|e_xy| m", "max|z_s-z_d| m", "diverged")


def reproduce_3d(out: str, inversion: str = "linear", params=None) -> list[dict]:
    import jaxemu as je
    from jaxemu.control.trajectory3d import TRIALS_3D, paper_trial_3d
    from jaxemu.io.plots3d import plot_rollout_3d

    params = je.paper_params() if params is None else params
    rows = []
    for mode in je.MODES:
        for trial in (1, 2):
            r = je.simulate(paper_trial_3d(trial), je.default_gains_3d(mode), params, mode=mode,
                            inversion=inversion)
            e = je.tracking_errors(r)
            row = {"mode": mode, "trial": trial, **{k: float(getattr(e, k)) for k in COLUMNS_3D},
                   "diverged": bool(r.diverged)}
            rows.append(row)
            z0, phi0, pitch0, _ = TRIALS_3D[trial]
            title = (f"3-D trial {trial}: descent from {-z0:.0f} m, roll {phi0:.2f} rad, pitch "
                     f"{pitch0:.2f} rad; mode '{mode}', default gains, {inversion} inversion "
                     f"(max |z_h - z_s| = {row['max_ez']:.2f} m)")
            plot_rollout_3d(r, os.path.join(out, f"trial{trial}_{mode}_3d.png"), title)
    return rows


def format_table(rows, columns=COLUMNS, header=HEADER) -> str:
    widths = [max(len(h), 9) for h in header]
    line = "  ".join(h.rjust(w) for h, w in zip(header, widths))
    out = [line, "-" * len(line)]
    for r in rows:
        cells = [r["mode"], str(r["trial"])] + [f"{r[k]:.4g}" for k in columns] + [str(r["diverged"])]
        out.append("  ".join(c.rjust(w) for c, w in zip(cells, widths)))
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxemu", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    rp = sub.add_parser("reproduce", help="the paper's two trials in all modes, table + PNGs")
    rp.add_argument("--out", default="out", help="folder for the PNG figures (default: out)")
    rp.add_argument("--inversion", choices=("linear", "coupled"), default="linear",
                    help="reference-stick inversion (default: linear, the paper's)")
    rp.add_argument("--float64", action="store_true", help="run in double precision")
    rp.add_argument("--params", help="params file (docs/model.md section 12) of the helicopter model")
    rp.add_argument("--dims", type=int, choices=(2, 3), default=2,
                    help="2: the paper's planar trials (default); 3: the trials in 3-D, four "
                         "sticks (docs/3d.md)")
    args = ap.parse_args(argv)
    if args.float64:
        import jax
        jax.config.update("jax_enable_x64", True)
    params = None
    from jaxemu.core.jsonio import check_output_paths
    from jaxemu.io.paramsfile import load_params_file
    try:
        check_output_paths(out=args.out, folders=("out",))
        if args.params:
            params = load_params_file(args.params)["params"]
    except ValueError as e:                             # ParamsFileError too
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.dims == 3:
        rows = reproduce_3d(args.out, args.inversion, params)
        print(format_table(rows, COLUMNS_3D, HEADER_3D))
        print("\ne_xy: the horizontal distance helicopter - spacecraft (attitude tracking does "
              "not hold position; docs/3d.md)")
        print(f"figures: {os.path.abspath(args.out)}/trial{{1,2}}_{{paper,literal,feedback}}"
              "_3d.png")
        return 0
    rows = reproduce(args.out, args.inversion, params)
    print(format_table(rows))
    print("\ne_y: the lateral distance helicopter - spacecraft (the paper's emulation tracks "
          "height and roll, not lateral position; docs/model.md section 7)")
    print(f"figures: {os.path.abspath(args.out)}/trial{{1,2}}_{{paper,literal,feedback}}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
