"""End-of-run report of a tuning: error table (start vs tuned, training vs held-out) and PNGs."""
from __future__ import annotations

import math
import textwrap

import numpy as np

import jaxemu as je
from jaxemu.io.gainsfile import decode_tree

from jaxemu.core.options import LATERAL_NOTE

from .evaluate import evaluate_cases, summarise
from .optim import from_theta

__all__ = ["evaluation", "format_table", "plot_loss", "plot_worst", "plot_learned_parts",
           "learned_parts", "paper_trials", "margins_summary", "format_margins"]


def evaluation(cfg, train, start: je.Gains, tuned: je.Gains, params=None,
               tuned_options: dict | None = None) -> dict:
    """{"start"|"tuned": {"train"|"heldout": summary}}, the worst held-out case and the
    largest helicopter roll on the held-out set of each gain set. `tuned_options`: the tuned
    file's options (with tuned lateral gains), default cfg.options."""
    kind = cfg.kind
    held = kind.heldout(cfg.scenario_ranges, train)
    cols = [kind.to_columns(b) for b in (train, held)]
    both = kind.from_columns({k: np.concatenate([c[k] for c in cols]) for k in cols[0]})
    nt = len(cols[0]["z0"])                 # one batch: one compiled program per gain set
    opts = {"start": cfg.options, "tuned": cfg.options if tuned_options is None
            else tuned_options}
    net = opts["tuned"].get("learned")
    if net is not None and opts["start"].get("learned") is None:
        # the start gains fly the tuned network's structure untrained (its correction 0.0):
        # one compiled program for both gain sets
        from jaxemu.emulation.learned import as_learned, untrained
        opts["start"] = {**opts["start"], "learned": untrained(as_learned(net))}
    out, worst, roll = {}, None, {}
    for name, g in (("start", start), ("tuned", tuned)):
        out[name] = {}
        res_both = evaluate_cases(g, both, mode=cfg.mode, options=opts[name], params=params,
                                  keep_untrained=True)
        for set_name, sl in (("train", slice(0, nt)), ("heldout", slice(nt, None))):
            res = {k: v[sl] for k, v in res_both.items()}
            out[name][set_name] = summarise(res)
            if set_name == "heldout":
                big = lambda k: float(np.max(res[k][~res["diverged"]], initial=0.0))
                roll[name] = big("max_roll_h")
                if "max_pitch_h" in res:    # 3-D: the heave gain is cos(phi) cos(theta)
                    roll[name] = math.acos(math.cos(roll[name]) * math.cos(big("max_pitch_h")))
            if name == "tuned" and set_name == "heldout":
                key = ("max_ez" if cfg.track != "position" else
                       "max_ehor" if "max_ehor" in res else "max_ey")   # 3-D: horizontal
                i = int(np.nanargmax(np.where(res["diverged"], np.inf, res[key])))
                worst = {k: float(res[k][i]) for k in cfg.kind.columns}
    out["worst_heldout"] = worst
    out["max_roll_heldout"] = roll
    return out


def paper_trials(cfg, gains_by_name: dict, params=None) -> dict:
    """max/RMS e_z on trials 1 and 2 for each named gain set (protocol "paper" reporting)."""
    tr = je.landing_trajectory(np.array([je.TRIAL_1[0], je.TRIAL_2[0]]),
                               np.array([je.TRIAL_1[1], je.TRIAL_2[1]]), np.array([10.0, 10.0]))
    out = {}
    for name, g in gains_by_name.items():
        res = evaluate_cases(g, tr, mode=cfg.mode, options=cfg.options, params=params)
        out[name] = {f"trial{i + 1}": {"max_ez": float(res["max_ez"][i]),
                                       "rms_ez": float(res["rms_ez"][i])} for i in range(2)}
    return out


def format_table(ev: dict, lateral_tracked: bool = True) -> str:
    """The report's table; without `lateral_tracked` (track "attitude") a footnote says that
    the lateral column is not an emulation error the run tried to keep small."""
    if "max_etheta" in ev["tuned"]["heldout"]:
        table, col = _format_table_3d(ev), "max|e_xy|"
    else:
        table, col = _format_table_2d(ev), "max|e_y|"
    return table if lateral_tracked else table + "\n" + LATERAL_NOTE.format(col=col)


def _format_table_2d(ev: dict) -> str:
    divert = "landed" in ev["tuned"]["heldout"]
    head = (f"{'gains':>6} {'set':>8} {'n':>4} {'max|e_z| m':>11} {'rms e_z m':>10} "
            f"{'max|e_phi| rad':>15} {'rms e_phi rad':>14} {'max|e_y| m':>11} {'diverged':>8}"
            + (f" {'landed':>7}" if divert else ""))
    lines = [head, "-" * len(head)]
    for name in ("start", "tuned"):
        for s in ("train", "heldout"):
            r = ev[name][s]
            lines.append(f"{name:>6} {s:>8} {r['n']:>4} {r['max_ez']:>11.4g} {r['rms_ez']:>10.4g} "
                         f"{r['max_ephi']:>15.4g} {r['rms_ephi']:>14.4g} {r['max_ey']:>11.4g} "
                         f"{r['diverged']:>8}" + (f" {r['landed']:>7}" if divert else ""))
    return "\n".join(lines)


_COLUMNS_3D = (("max|e_z| m", "max_ez"), ("rms e_z m", "rms_ez"), ("max|e_phi|", "max_ephi"),
               ("max|e_theta|", "max_etheta"), ("max|e_psi|", "max_epsi"),
               ("max|e_xy| m", "max_ehor"))


def _format_table_3d(ev: dict) -> str:
    """The 3-D table: e_z, the three attitude errors [rad] and the horizontal error."""
    divert = "landed" in ev["tuned"]["heldout"]
    head = f"{'gains':>6} {'set':>8} {'n':>4} " + " ".join(f"{h:>12}" for h, _ in _COLUMNS_3D) \
        + f" {'diverged':>8}" + (f" {'landed':>7}" if divert else "")
    lines = [head, "-" * len(head)]
    for name in ("start", "tuned"):
        for s in ("train", "heldout"):
            r = ev[name][s]
            lines.append(f"{name:>6} {s:>8} {r['n']:>4} "
                         + " ".join(f"{r[k]:>12.4g}" for _, k in _COLUMNS_3D)
                         + f" {r['diverged']:>8}" + (f" {r['landed']:>7}" if divert else ""))
    return "\n".join(lines)


def margins_summary(cfg, gains: je.Gains, max_roll: float | None = None, params=None,
                    options: dict | None = None) -> dict:
    """docs/model.md section 13's margins of both loops at hover and, with `max_roll` [rad], the worst of each
    over the landings' roll range: along a rollout the height loop is the hover loop with its
    gain times cos(phi_h) (the roll loop does not change), so the range is covered by 21
    scales in [cos(max_roll), 1]. With the config's requirements: whether all are met.
    `options` (default cfg.options): with adapt != "none" the loops include the adaptation
    (`jaxemu.analysis.composed`; the heave-gain scale then acts on the PID's gains only)."""
    from jaxemu.cli.margins import margins_report, to_json
    from jaxemu.analysis.composed import margins_with_options
    from jaxemu.analysis.requirements import scaled_loop
    params = je.paper_params() if params is None else params
    options = cfg.options if options is None else options
    options = {k: v for k, v in options.items() if k != "learned"}     # the PID's loops
    hover = margins_report(gains, params, cfg.dt, options=options)
    out = {"hover": to_json(hover)}
    ok = all(m["stable"] for m in hover.values())
    req = cfg.margins
    if req is not None:
        ok = all(req.met(m) for m in hover.values())
    if max_roll is not None:
        worst = {}
        for s in np.linspace(math.cos(max_roll), 1.0, 21):
            m = margins_with_options(scaled_loop(gains, "height", s), "height", params,
                                     options=options, dt=cfg.dt)
            if req is not None:
                ok &= req.met(m)
            if not m["stable"]:
                worst = {"stable": False}
                ok = False
                break
            for k, f in (("gain_margin_db", lambda a, b: min(abs(a), abs(b))),
                         ("phase_margin_deg", min), ("delay_margin_s", min), ("ms", max)):
                worst[k] = m[k] if k not in worst else f(worst[k], m[k])
            worst["stable"] = True
        out["height_along_heldout"] = {"max_roll_rad": max_roll, **{
            k: (v if isinstance(v, bool) else float(v)) for k, v in worst.items()}}
    if req is not None:
        import dataclasses
        out["requirements"] = dataclasses.asdict(req)
    out["met"] = bool(ok)
    return out


def format_margins(by_name: dict) -> str:
    """Table rows of `margins_summary` results, one per gain set and loop."""
    head = (f"{'gains':>6} {'loop':>6} {'GM dB':>7} {'PM deg':>7} {'DM s':>7} {'Ms':>6} "
            f"{'alpha':>6} {'w_gc':>7}   along held-out (height): |GM| PM DM Ms")
    lines = [head, "-" * len(head)]
    g = lambda v, p: ("inf" if v == "inf" else "-" if v is None else f"{v:.{p}f}")
    for name, ms in by_name.items():
        for loop, m in ms["hover"].items():
            tail = ""
            a = ms.get("height_along_heldout")
            if loop == "height" and a:
                tail = ("   unstable" if not a.get("stable") else
                        f"   {a['gain_margin_db']:.2f} {a['phase_margin_deg']:.1f} "
                        f"{a['delay_margin_s']:.4f} {a['ms']:.3f}")
            if not m["stable"]:
                lines.append(f"{name:>6} {loop:>6}  UNSTABLE")
                continue
            lines.append(f"{name:>6} {loop:>6} {g(m['gain_margin_db'], 2):>7} "
                         f"{g(m['phase_margin_deg'], 2):>7} {g(m['delay_margin_s'], 4):>7} "
                         f"{g(m['ms'], 3):>6} {g(m['disk_alpha'], 3):>6} "
                         f"{g(m['gain_crossover_rad_s'], 2):>7}{tail}")
        if "requirements" in ms:
            lines.append(f"{'':>6} requirements {ms['requirements']}: "
                         f"{'met' if ms['met'] else 'NOT met'}")
    return "\n".join(lines)


def loss_label(cfg) -> str:
    """What the loss history is: the fixed training batch's, or each robust step's fresh
    batch's (a new draw every step, so its ups and downs are partly the draw's), with the
    margin penalty when there is one."""
    what = (f"{cfg.robust} loss on each step's fresh uncertain batch" +
            (f" (CVaR {cfg.alpha})" if cfg.robust == "cvar" else "")
            if cfg.robust else "loss on the fixed training batch")
    return what + (" + margin penalty" if cfg.margins is not None else "")


def plot_loss(history, path: str, title: str, stage_break: int | None = None,
              label: str = "training loss") -> str:
    from jaxemu.io.plots import pyplot, save_figure
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(np.arange(1, len(history) + 1), history, lw=1.5, label=label)
    if stage_break:
        ax.axvline(stage_break, color="k", ls=":", label="stage 2: D, D1 on the batch")
    ax.set_xlabel("optimiser step")
    ax.set_ylabel("loss (time-averaged normalised squared error)")
    # long option lists (adaptation, trim, a network) would run past the figure's edge
    ax.set_title("\n".join(textwrap.fill(line, 80) for line in title.splitlines()),
                 fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    return save_figure(plt, fig, path, "")


def plot_worst(cfg, gains: je.Gains, case: dict, path: str, params=None,
               options: dict | None = None) -> str:
    sc, r = _fly(cfg, gains, case, params, options)
    return cfg.kind.plot(r, sc, case, cfg.mode, path)


def _fly(cfg, gains: je.Gains, case: dict, params=None, options: dict | None = None, **over):
    """(the scenario of `case`, its rollout) with the run's options (`over` replacing some)."""
    params = je.paper_params() if params is None else params
    opts = {**dict(cfg.options if options is None else options), **over}
    sc = cfg.kind.from_columns({k: np.asarray(v) for k, v in case.items()})
    return sc, je.simulate(sc, gains, params, mode=cfg.mode, **opts)


def learned_parts(cfg, gains: je.Gains, case: dict, params=None, options: dict | None = None):
    """The parts of `jaxemu.io.plots.plot_learned` on one case: the rollout with the file's
    network and the same one without it (options' "learned" set to None). The spacecraft side
    is the same in both (it does not see the helicopter), so with reference="spacecraft" and
    no adaptation the network's correction is exactly the difference of the two reference
    sticks; with adaptation the difference also holds the adaptation's own change, and with
    the catch-up inside the stick limits the two runs may pick different catch-up horizons
    (its first 2N steps then differ by more than the network). A 3-D case gives all four
    sticks."""
    opts = dict(cfg.options if options is None else options)
    _, r = _fly(cfg, gains, case, params, opts)
    _, r0 = _fly(cfg, gains, case, params, opts, learned=None)
    a = lambda x: np.asarray(x, float)
    parts = {"t": a(r.t), "e_z": a(r.z_h) - a(r.z_s), "e_z_without": a(r0.z_h) - a(r0.z_s),
             "ref_label": "inversion's reference" + (" with the catch-up"
                                                     if opts.get("catch_up") else "")}
    for key in ("coll", "roll") + (("pitch", "yaw") if hasattr(r, "delta_pitch") else ()):
        ref, ref0 = a(getattr(r, f"delta_{key}ref")), a(getattr(r0, f"delta_{key}ref"))
        parts[key] = {"ref": ref0, "learned": ref - ref0, "law": a(getattr(r, f"delta_{key}")) - ref}
    return parts


def plot_learned_parts(cfg, gains: je.Gains, case: dict, path: str, params=None,
                       options: dict | None = None) -> str:
    """The report's figure of the learned correction beside the stick law's part on `case`
    (the worst held-out landing): `learned_parts`, then `jaxemu.io.plots.plot_learned`."""
    from jaxemu.io.plots import plot_learned
    parts = learned_parts(cfg, gains, case, params, options)
    where = ", ".join(f"{k} {float(v):.4g}" for k, v in case.items() if k in cfg.kind.columns[:3])
    adapt = dict(cfg.options if options is None else options).get("adapt", "none")
    note = ("" if adapt == "none"
            else f" (the correction also holds the {adapt} adaptation's change)")
    return plot_learned(parts, path, f"learned feed-forward on the worst held-out case: {where}"
                                     f"{note}")


def stage1_gains(payload) -> je.Gains | None:
    c = payload["checkpoint"]
    if c.get("stage1_theta") is None:
        return None
    theta = decode_tree(c["stage1_theta"], je.Gains(*[0.0] * 8))     # paper protocol: Gains
    return from_theta(theta, np.asarray(c["scales"]))
