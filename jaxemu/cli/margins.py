"""Command line: the stability margins of a gains file's `feedback` loops (docs/model.md section 13).

    python -m jaxemu.margins GAINS.json [--params P.json] [--json OUT.json] [--plot bode.png]
                             [--along Z0 PHI0 TF --plot-time margins_t.png]

Prints the table of both loops at hover; --json writes {"height": {...}, "roll": {...}}
(infinite values as "inf"); --plot draws Bode and Nyquist plots with the margins marked;
--along flies the landing (the file's options honoured) and reports the margins along it,
the helicopter linearised at every 10th step (--plot-time: margins against time). An unstable
loop is reported as such with its closed-loop poles (exit 0). Margins apply to the
`feedback` law only: the `paper` and `literal` PIDs act on spacecraft-side signals and close
no loop through the helicopter (exit 2), as does a malformed file. A file with a learned
feed-forward (options "learned", docs/model.md section 15) is analysed as it is: the network
reads only spacecraft-side signals, so the loops and their margins are the PID's (a line says
so); --along flies the landing with it.
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np

__all__ = ["main", "margins_report", "format_table"]

KEYS = ("gain_margin_db", "phase_margin_deg", "disk_alpha", "disk_gain_range",
        "disk_phase_deg", "delay_margin_s", "gain_crossover_rad_s", "phase_crossover_rad_s",
        "ms", "stable")


def margins_report(gains, params, dt: float = 0.01, options: dict | None = None) -> dict:
    """{loop: loop_margins dict} for both loops, unstable loops' margins set to None. With a
    gains file's `options` of adapt != "none", the loops include the adaptation
    (`jaxemu.analysis.composed`)."""
    from ..analysis.composed import margins_with_options
    from ..analysis.stability import loops_of
    out = {}
    for loop in loops_of(gains):
        m = margins_with_options(gains, loop, params, options=options, dt=dt)
        if not m["stable"]:
            m = {**{k: None for k in KEYS}, "stable": False,
                 "closed_loop_poles": m["closed_loop_poles"]}
        out[loop] = m
    return out


def to_json(report: dict) -> dict:
    """JSON form: infinities as "inf", NaN as null, poles as [re, im] pairs."""
    from ..core.jsonio import json_number
    conv = lambda v: ([conv(x) for x in v] if isinstance(v, (list, tuple)) else
                      v if v is None or isinstance(v, bool) else json_number(v))
    out = {}
    for loop, m in report.items():
        d = {k: conv(m[k]) for k in KEYS}
        d["closed_loop_poles"] = [[p.real, p.imag] for p in m["closed_loop_poles"]]
        out[loop] = d
    return out


def format_table(report: dict) -> str:
    head = (f"{'loop':>6} {'GM dB':>8} {'PM deg':>8} {'DM s':>8} {'Ms':>6} {'alpha':>6} "
            f"{'disk gain':>15} {'disk phase':>10} {'w_gc r/s':>9} {'w_pc r/s':>9}  stable")
    lines = [head, "-" * len(head)]
    f = lambda v, w, p: f"{v:>{w}.{p}f}" if v is not None and math.isfinite(v) else \
        f"{'inf' if v is not None and not math.isnan(v) else '-':>{w}}"
    for loop, m in report.items():
        if not m["stable"]:
            poles = ", ".join(f"{p.real:.4g}{p.imag:+.4g}j" for p in m["closed_loop_poles"]
                              if abs(p) >= 1.0)
            lines.append(f"{loop:>6}  UNSTABLE: closed-loop poles outside the unit circle: "
                         f"{poles}")
            continue
        lo, hi = m["disk_gain_range"]
        rng = f"[{lo:.3f}, {hi:.3f}]" if math.isfinite(hi) else f"[{lo:.3f}, inf]"
        lines.append(f"{loop:>6} {f(m['gain_margin_db'], 8, 2)} {f(m['phase_margin_deg'], 8, 2)} "
                     f"{f(m['delay_margin_s'], 8, 4)} {f(m['ms'], 6, 3)} "
                     f"{f(m['disk_alpha'], 6, 3)} {rng:>15} {f(m['disk_phase_deg'], 10, 2)} "
                     f"{f(m['gain_crossover_rad_s'], 9, 2)} "
                     f"{f(m['phase_crossover_rad_s'], 9, 2)}  yes")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxemu.margins",
                                 description="Stability margins of a gains file's feedback "
                                             "loops (docs/model.md section 13).")
    ap.add_argument("gains", help="gains file (python -m tuning.tune) of mode 'feedback'")
    ap.add_argument("--params", help="params file (docs/model.md section 12) for the helicopter model")
    ap.add_argument("--json", dest="json_out", help="write the margins here")
    ap.add_argument("--plot", help="Bode and Nyquist plots of both loops (PNG)")
    ap.add_argument("--along", type=float, nargs=3, metavar=("Z0", "PHI0", "TF"),
                    help="also the margins along this landing")
    ap.add_argument("--plot-time", help="with --along: margins against time (PNG)")
    ap.add_argument("--float64", action="store_true", help="double precision")
    a = ap.parse_args(argv)
    import jax
    if a.float64:
        jax.config.update("jax_enable_x64", True)
    from ..io.gainsfile import GainsFileError, load_gains_file
    from ..core.params import paper_params
    from ..io.paramsfile import ParamsFileError, load_params_file
    from ..core.jsonio import check_output_paths, png_path
    try:
        check_output_paths(json=a.json_out, plot=a.plot and png_path(a.plot),
                           plot_time=a.plot_time and png_path(a.plot_time))
        gf = load_gains_file(a.gains)
        if gf["mode"] != "feedback":
            raise ValueError(
                f"{a.gains} is a {gf['mode']!r} gains file: margins apply to the 'feedback' "
                f"law only (in 'paper' and 'literal' the PID acts on spacecraft-side signals, "
                f"so no loop closes through the helicopter)")
        params = load_params_file(a.params)["params"] if a.params else paper_params()
        if a.plot_time and not a.along:
            raise ValueError("--plot-time needs --along Z0 PHI0 TF")
        if a.along and gf["dims"] == 3:
            raise ValueError(f"{a.gains} is a 3-D gains file: --along linearises the planar "
                             "helicopter; the 3-D loops are analysed at hover (docs/3d.md)")
        if a.along:
            z0, phi0, tf = a.along
            if not (z0 < 0 and tf > 0 and math.isfinite(phi0)):
                raise ValueError(f"--along needs z0 < 0 and tf > 0, got {a.along}")
    except (GainsFileError, ParamsFileError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    dt = gf["options"].get("dt", 0.01)
    loop_options = {k: v for k, v in gf["options"].items() if k != "learned"}
    report = margins_report(gf["gains"], params, dt, options=loop_options)
    adapt = gf["options"].get("adapt", "none")
    print(f"{a.gains}: feedback loops at hover (dt = {dt} s)"
          + (f", with the {adapt!r} adaptation in the loop (converged at hover)"
             if adapt != "none" else ""))
    print(format_table(report))
    if gf["options"].get("learned") is not None:
        from ..emulation.learned import as_learned
        print(f"learned feed-forward {as_learned(gf['options']['learned']).describe()}: the "
              "loops above are the PID's; the network is a feed-forward outside them (it "
              "reads no helicopter state), so it changes no margin")
    out = {**to_json(report)}
    if a.along:
        along = _along(gf, params, a.along)
        out["along"] = along["json"]
        print(along["text"])
        if a.plot_time:
            from ..io.plots import plot_margins_along
            print("wrote", plot_margins_along(along["raw"], a.plot_time,
                                              f"margins along z0 = {a.along[0]:g} m, phi0 = "
                                              f"{a.along[1]:g} rad, tf = {a.along[2]:g} s"))
    if a.json_out:
        from ..core.jsonio import write_json_atomic
        write_json_atomic(a.json_out, out)
        print("wrote", a.json_out)
    if a.plot:
        from ..io.plots import plot_margins
        print("wrote", plot_margins(gf["gains"], params, report, a.plot, dt=dt,
                                    title=f"{a.gains}: feedback loops at hover"))
    return 0


def _along(gf, params, along):
    from ..core.jsonio import json_number
    from ..engine.simulation import simulate
    from ..analysis.stability import LOOPS, margins_along
    from ..control.trajectory import landing_trajectory
    r = simulate(landing_trajectory(*along), gf["gains"], params, mode="feedback",
                 **gf["options"])
    dt = gf["options"].get("dt", 0.01)
    adapt = gf["options"].get("adapt", "none")
    if adapt == "none":
        m = margins_along(gf["gains"], r, params, dt=dt)
        how = ""
    else:
        m = _composed_along(gf, params, r, dt)
        how = (f" (the {adapt!r} adaptation in the loop: the hover loops with the heave gain "
               "times cos(phi_h))")
    lines, js = [f"along the landing {tuple(along)} ({len(m['t'])} points):{how}"], {}
    for loop in LOOPS:
        g = m[loop]
        worst = {"gain_margin_db": float(np.min(np.abs(g.gain_margin_db))),
                 "phase_margin_deg": float(np.min(g.phase_margin_deg)),
                 "delay_margin_s": float(np.min(g.delay_margin_s)),
                 "ms": float(np.max(g.ms)), "stable": bool(np.all(g.spectral_radius < 1))}
        js[loop] = {k: (v if isinstance(v, bool) else json_number(v)) for k, v in worst.items()}
        lines.append(f"{loop:>6}: worst |GM| {worst['gain_margin_db']:.2f} dB, PM "
                     f"{worst['phase_margin_deg']:.2f} deg, DM {worst['delay_margin_s']:.4f} s, "
                     f"Ms {worst['ms']:.3f}, stable throughout: {worst['stable']}")
    return {"json": js, "text": "\n".join(lines), "raw": m}


def _composed_along(gf, params, rollout, dt, every: int = 10):
    """Margins along a landing of an adaptive file's loops: along a rollout the height loop
    is the hover loop with the heave gain times cos(phi_h) and the roll loop does not change
    (docs/model.md section 13), so each sample's height margins are the composed hover loop's
    with the PID's heave gains scaled (`scaled_loop`, as the tuner's report does)."""
    from types import SimpleNamespace
    from ..analysis.composed import margins_with_options
    from ..analysis.requirements import scaled_loop
    t = np.asarray(rollout.t)
    idx = np.arange(0, len(t) - 1, every)
    idx = idx[np.asarray(rollout.valid_input)[idx]]
    phi = np.asarray(rollout.helicopter.phi)[idx]
    keys = ("gain_margin_db", "phase_margin_deg", "delay_margin_s", "ms")

    def pack(ms):
        rho = [0.0 if m["stable"] else 2.0 for m in ms]       # only < 1 or not is used
        return SimpleNamespace(**{k: np.array([float(m[k]) for m in ms]) for k in keys},
                               spectral_radius=np.array(rho))
    g = gf["gains"]
    o = {k: v for k, v in gf["options"].items() if k != "learned"}
    height = [margins_with_options(scaled_loop(g, "height", float(np.cos(p))), "height", params,
                                   options=o, dt=dt) for p in phi]
    roll = margins_with_options(g, "roll", params, options=o, dt=dt)
    return {"t": t[idx], "height": pack(height), "roll": pack([roll] * len(idx))}


if __name__ == "__main__":
    sys.exit(main())
