"""Gradient tuning of the emulator gains over batches of landing trajectories: the CLI.

    python -m tuning.tune [--mode paper|literal|feedback] [--protocol joint|paper] [--steps N]
                          [--seed S] [--out FILE] [--resume] [--float64] ...

The configuration is `tuning.config.TuneConfig`, the loop `tuning.loop.tune`. FILE (default
gains.json) is written atomically every K steps and at the end; --resume continues from it
with its stored configuration (an explicitly given option that differs from it is an error)
and ends bit-for-bit where an uninterrupted run ends.
"""
from __future__ import annotations

import argparse
import os
import sys

import jax

import jaxemu as je
from jaxemu.io.gainsfile import GainsFileError, read_gains_file
from jaxemu.core.jsonio import check_output_paths, write_json_atomic

from jaxemu.scenarios.landing3d import Ranges3D

from .batches import default_ranges
from .config import PROTOCOLS, SCALES, TuneConfig
from .loop import robust_batch, training_batch, tune
from .loss import LossConfig
from jaxemu.analysis.requirements import MarginRequirements

__all__ = ["TuneConfig", "tune", "training_batch", "robust_batch", "main", "PROTOCOLS"]


def _parser(suppress: bool = False) -> argparse.ArgumentParser:
    """The CLI; with `suppress`, every default is SUPPRESS (to see what was given)."""
    ap = argparse.ArgumentParser(
        prog="python -m tuning.tune", formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="Fit the emulator's PID and D/D1 gains by gradient descent (Adam) through "
                    "the closed loop, over a batch of landing trajectories.",
        argument_default=argparse.SUPPRESS if suppress else None)
    d = (lambda v: argparse.SUPPRESS) if suppress else (lambda v: v)
    ap.add_argument("--mode", choices=je.MODES, default=d("paper"), help="stick law")
    ap.add_argument("--protocol", choices=PROTOCOLS, default=d("joint"),
                    help="joint: all 8 gains on the batch; paper: PID on trial 1, then D, D1")
    ap.add_argument("--steps", type=int, default=d(300), help="optimiser steps")
    ap.add_argument("--seed", type=int, default=d(0), help="PRNG seed of the training batch")
    ap.add_argument("--out", default=d("gains.json"), help="gains file (also the checkpoint)")
    ap.add_argument("--resume", action="store_true",
                    help="continue from --out's checkpoint with its stored configuration")
    ap.add_argument("--float64", action="store_true", help="run in double precision")
    ap.add_argument("--batch", type=int, default=d(64), help="training trajectories")
    ap.add_argument("--grid", action="store_true", help="grid training batch (~batch points)")
    ap.add_argument("--lr", type=float, default=d(0.1), help="Adam learning rate (scaled gains)")
    ap.add_argument("--clip", type=float, default=d(1.0), help="gradient global-norm clip")
    ap.add_argument("--scales", choices=SCALES, default=d("curvature"),
                    help="the gains' scales for the optimiser: the loss curvature at the start "
                         "(one second-order program), or fixed: each gain's start value (no "
                         "such program; for short runs and quick checks)")
    ap.add_argument("--z0", type=float, nargs=2, metavar=("LO", "HI"),
                    help="initial z range [m] (negative: above ground); default per mode")
    ap.add_argument("--phi0", type=float, nargs=2, metavar=("LO", "HI"), help="initial roll [rad]")
    ap.add_argument("--tf", type=float, nargs=2, metavar=("LO", "HI"), help="duration range [s]")
    _dims_arguments(ap, d)
    ap.add_argument("--amax", type=float, default=d(12.0),
                    help="feasibility: keep 6|z0|/tf^2 <= amax [m/s^2]")
    ap.add_argument("--inversion", choices=je.INVERSIONS, default=d("coupled"),
                    help="reference-stick inversion (simulate option; 'linear' is the paper's "
                         "and simulate's default, but leaves the roll/heave coupling that no "
                         "gain of the paper/literal laws can see)")
    ap.add_argument("--reference", choices=je.REFERENCES, default=d("desired"),
                    help="invert the desired trajectory (SPEC) or the spacecraft's motion")
    ap.add_argument("--no-saturate", action="store_true", help="no stick limits")
    ap.add_argument("--scenario", choices=("landing", "divert"), default=d("landing"),
                    help="train on landing trajectories or on divert landings (docs/model.md "
                         "section 11, with --dims 3 section 14; needs --reference spacecraft)")
    ap.add_argument("--track", choices=je.TRACKS, default=d("attitude"),
                    help="what the helicopter emulates: attitude (h, phi) or position (h, y; "
                         "tunes the lateral gains too; needs --mode feedback --reference "
                         "spacecraft)")
    _start_arguments(ap, d)
    ap.add_argument("--track-weight", type=float, default=d(1.0),
                    help="with --track position: 1 = position, 0 = attitude")
    ap.add_argument("--y1", type=float, nargs=2, metavar=("LO", "HI"),
                    help="planar divert target range [m] (--scenario divert; in 3-D: "
                         "--distance, --bearing)")
    ap.add_argument("--y-scale", type=float, default=d(1.0),
                    help="loss: e_y scale [m] (--track position)")
    ap.add_argument("--z-scale", type=float, default=d(1.0), help="loss: e_z scale [m]")
    ap.add_argument("--phi-scale", type=float, default=d(0.01), help="loss: e_phi scale [rad]")
    ap.add_argument("--effort", type=float, default=d(0.0), help="loss: stick-rate weight")
    ap.add_argument("--saturation", type=float, default=d(0.0), help="loss: stick-excess weight")
    ap.add_argument("--psi-scale", type=float, default=d(None),
                    help="loss: e_psi scale [rad] of a 3-D run (default: --phi-scale)")
    ap.add_argument("--peak", type=float, default=d(0.0),
                    help="loss: weight of each landing's (max|e_z| / z-scale)^2 (minimax in time)")
    ap.add_argument("--worst-p", type=float, default=d(1.0),
                    help="loss: batch power mean exponent (1 = mean, larger = soft max)")
    ap.add_argument("--robust", choices=("mean", "cvar"),
                    help="fresh uncertain batch each step (model spreads of "
                         "jaxemu.ScenarioDist; with --dims 3 ScenarioDist3D's, the 3-D "
                         "constants too); minimise its mean or CVaR")
    ap.add_argument("--alpha", type=float, default=d(0.9), help="CVaR level for --robust cvar")
    _margin_arguments(ap, d)
    ap.add_argument("--params", help="params file (docs/model.md section 12) of the helicopter model (plants and "
                                     "the emulator's model)")
    ap.add_argument("--spread", choices=("uniform", "identified"), default=d("uniform"),
                    help="--robust plants: uniform relative spreads, or drawn from --params' "
                         "identified covariance")
    ap.add_argument("--checkpoint-every", type=int, default=d(25),
                    help="steps between checkpoints")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--no-report", action="store_true", help="skip the final table and PNGs")
    return _learned_args(ap, d)


def _learned_args(ap, d) -> argparse.ArgumentParser:
    """The learned feed-forward's flags (docs/learned.md) added to `ap`."""
    _learned_arguments(ap, d)
    return ap


def _margin_arguments(ap, d) -> None:
    ap.add_argument("--min-gain-margin", type=float, metavar="DB",
                    help="feedback loops: gain margin at least this [dB] (docs/model.md section 13)")
    ap.add_argument("--min-phase-margin", type=float, metavar="DEG",
                    help="feedback loops: phase margin at least this [deg]")
    ap.add_argument("--max-ms", type=float, metavar="MS",
                    help="feedback loops: sensitivity peak Ms at most this")
    ap.add_argument("--min-delay-margin", type=float, metavar="S",
                    help="feedback loops: delay margin at least this [s]")
    ap.add_argument("--margin-weight", type=float, default=d(1.0),
                    help="weight of the margin penalty in the loss")


def _learned_arguments(ap, d) -> None:
    ap.add_argument("--learned", choices=("mlp",),
                    help="also train a learned feed-forward on the reference sticks "
                         "(docs/learned.md): a multilayer perceptron of spacecraft-side signals")
    ap.add_argument("--learned-width", type=int, default=d(32),
                    help="with --learned: units per hidden layer")
    ap.add_argument("--learned-depth", type=int, default=d(2),
                    help="with --learned: hidden layers")
    ap.add_argument("--learned-lr", type=float, default=d(1e-3),
                    help="with --learned: Adam learning rate of the network's weights")
    ap.add_argument("--freeze-gains", action="store_true",
                    help="with --learned: train the network alone, the gains held")


def _start_arguments(ap, d) -> None:
    """The emulator's options of what it knows at the start: adaptation, catch-up, trim."""
    ap.add_argument("--adapt", choices=("none", "disturbance", "parameters"), default=d("none"),
                    help="adaptive emulation (jaxemu.emulation.adaptation): disturbance observers, or "
                         "online estimates of z_w, the thrust constant and the actuator gain; "
                         "its bandwidths / forgetting / prior are tuned with the gains")
    ap.add_argument("--catch-up", type=int, default=d(0), metavar="N", help="collective "
                    "catch-up over the first N steps (simulate option catch_up; 0: none)")
    ap.add_argument("--trim", choices=je.TRIMS, default=d("model"),
                    help="the emulator's collective trim: its model's (default), or measured "
                         "(the stick that held the helicopter's hover before the start; "
                         "simulate option trim, planar only)")


def _dims_arguments(ap, d) -> None:
    ap.add_argument("--dims", type=int, choices=(2, 3), default=d(2),
                    help="2: the plane; 3: four sticks, 3-D landings (docs/3d.md)")
    ap.add_argument("--pitch0", type=float, nargs=2, metavar=("LO", "HI"),
                    help="initial pitch range [rad] of 3-D scenarios (default: landings "
                         "+-pi/5, diverts 0)")
    ap.add_argument("--distance", type=float, nargs=2, metavar=("LO", "HI"),
                    help="3-D divert target distance sqrt(x1^2 + y1^2) range [m] (--dims 3 "
                         "--scenario divert; default 0 60, also bounded by the lateral rule)")
    ap.add_argument("--bearing", type=float, nargs=2, metavar=("LO", "HI"),
                    help="3-D divert target bearing atan2(y1, x1) range [rad] (--dims 3 "
                         "--scenario divert; default -pi pi)")


def _refuse_misplaced_ranges(a) -> None:
    """A range flag of another scenario or dimension is an error, not ignored."""
    divert, three = a.scenario == "divert", a.dims == 3
    if a.y1 and not divert:
        raise ValueError("--y1 sets the divert target range: it needs --scenario divert")
    if a.y1 and three:
        raise ValueError("--y1 is the planar divert target range; a 3-D divert's target is "
                         "set by its distance and bearing (--distance LO HI, --bearing LO HI; "
                         "jaxemu.DivertRanges3D has no x1 or y1 range)")
    for flag in ("distance", "bearing"):
        if getattr(a, flag) and not (divert and three):
            raise ValueError(f"--{flag} sets the 3-D divert target's {flag} range: it needs "
                             "--dims 3 --scenario divert")
    if a.pitch0 and not three:
        raise ValueError("--pitch0 is the 3-D scenarios' pitch range: it needs --dims 3")


def _range_fields(a) -> dict:
    """The config's ranges from the range flags: --z0, --tf, --phi0 set the training
    scenario's ranges (landing: `Ranges`; divert: `DivertRanges` with --y1; 3-D: `Ranges3D`
    with --pitch0, or `DivertRanges3D` with --pitch0, --distance, --bearing). A divert run
    keeps the mode's landing ranges in `ranges` (and `ranges3d`), as the plane always did."""
    _refuse_misplaced_ranges(a)
    divert, three = a.scenario == "divert", a.dims == 3
    pick = lambda flag, default: tuple(flag) if flag else default
    base = default_ranges(a.mode)
    ranges = (base if divert else je.Ranges(pick(a.z0, base.z0), pick(a.phi0, base.phi0),
                                            pick(a.tf, base.tf), a.amax))
    out = {"ranges": ranges}
    if three:
        out["ranges3d"] = Ranges3D(ranges.z0, ranges.phi0, ranges.tf, ranges.amax,
                                   pick(None if divert else a.pitch0, Ranges3D.pitch0))
    if divert:
        cls = je.DivertRanges3D if three else je.DivertRanges
        field = "divert_ranges3d" if three else "divert_ranges"
        root = cls()
        flags = {"z0": a.z0, "tf": a.tf, "phi0": a.phi0,
                 **({"pitch0": a.pitch0, "distance": a.distance, "bearing": a.bearing}
                    if three else {"y1": a.y1})}
        out[field] = cls(**{k: pick(v, getattr(root, k)) for k, v in flags.items()})
    return out


def _config_from_args(a) -> TuneConfig:
    options = {"inversion": a.inversion, "reference": a.reference, "saturate": not a.no_saturate,
               "track": a.track, "track_weight": a.track_weight, "adapt": a.adapt,
               "catch_up": a.catch_up, "trim": a.trim}
    loss = LossConfig(a.z_scale, a.phi_scale, a.y_scale, a.effort, a.saturation, a.worst_p,
                      peak=a.peak, psi_scale=a.psi_scale)
    margins = MarginRequirements(a.min_gain_margin, a.min_phase_margin, a.max_ms,
                                 a.min_delay_margin)
    model = None
    if a.params:
        from jaxemu.io.paramsfile import load_params_file, payload_to_json
        pf = load_params_file(a.params)
        model = {k: v for k, v in payload_to_json(pf).items()
                 if k in ("params", "free", "std", "correlation")}
    ranges = _range_fields(a)
    return TuneConfig(mode=a.mode, protocol=a.protocol, steps=a.steps, lr=a.lr, clip=a.clip,
                      batch=a.batch, grid=a.grid, loss=loss, options=options,
                      seed=a.seed, checkpoint_every=a.checkpoint_every, robust=a.robust,
                      alpha=a.alpha, margins=margins if margins.any else None,
                      margin_weight=a.margin_weight, scenario=a.scenario, model=model,
                      spread=a.spread, learned=a.learned, learned_width=a.learned_width,
                      learned_depth=a.learned_depth, learned_lr=a.learned_lr,
                      freeze_gains=a.freeze_gains, dims=a.dims, scales=a.scales, **ranges)


#: What each configuration flag sets, for the --resume comparison.
_FLAG_FIELDS = {
    "mode": lambda c: c.mode, "protocol": lambda c: c.protocol, "steps": lambda c: c.steps,
    "seed": lambda c: c.seed, "batch": lambda c: c.batch, "grid": lambda c: c.grid,
    "lr": lambda c: c.lr, "clip": lambda c: c.clip, "z0": lambda c: c.scenario_ranges.z0,
    "phi0": lambda c: c.scenario_ranges.phi0, "tf": lambda c: c.scenario_ranges.tf,
    "amax": lambda c: c.ranges.amax,
    "inversion": lambda c: c.options.get("inversion", je.OPTIONS["inversion"]),
    "reference": lambda c: c.options.get("reference", je.OPTIONS["reference"]),
    "no_saturate": lambda c: not c.options.get("saturate", True),
    "z_scale": lambda c: c.loss.z_scale, "phi_scale": lambda c: c.loss.phi_scale,
    "effort": lambda c: c.loss.effort, "saturation": lambda c: c.loss.saturation,
    "worst_p": lambda c: c.loss.worst_p, "peak": lambda c: c.loss.peak,
    "psi_scale": lambda c: c.loss.psi_scale,
    "robust": lambda c: c.robust,
    "alpha": lambda c: c.alpha, "checkpoint_every": lambda c: c.checkpoint_every,
    "min_gain_margin": lambda c: c.margins and c.margins.min_gain_margin_db,
    "min_phase_margin": lambda c: c.margins and c.margins.min_phase_margin_deg,
    "max_ms": lambda c: c.margins and c.margins.max_ms,
    "min_delay_margin": lambda c: c.margins and c.margins.min_delay_margin_s,
    "margin_weight": lambda c: c.margin_weight,
    "scenario": lambda c: c.scenario, "track": lambda c: c.track,
    "adapt": lambda c: c.options.get("adapt", "none"),
    "catch_up": lambda c: c.options.get("catch_up", 0),
    "trim": lambda c: c.options.get("trim", "model"),
    "track_weight": lambda c: c.options.get("track_weight", 1.0),
    "y1": lambda c: c.divert_ranges and c.divert_ranges.y1,
    "y_scale": lambda c: c.loss.y_scale, "spread": lambda c: c.spread,
    "params": lambda c: c.model and c.model["params"],
    "learned": lambda c: c.learned, "learned_width": lambda c: c.learned_width,
    "learned_depth": lambda c: c.learned_depth, "learned_lr": lambda c: c.learned_lr,
    "freeze_gains": lambda c: c.freeze_gains, "dims": lambda c: c.dims,
    "scales": lambda c: c.scales,
    "pitch0": lambda c: getattr(c.scenario_ranges, "pitch0", None),
    "distance": lambda c: getattr(c.scenario_ranges, "distance", None),
    "bearing": lambda c: getattr(c.scenario_ranges, "bearing", None),
}


def _resume_conflicts(argv, a, stored: TuneConfig, stored_x64: bool) -> list[str]:
    """Explicitly given options whose value differs from the stored configuration."""
    given = vars(_parser(suppress=True).parse_args(argv))
    if "robust" not in given:      # e.g. --spread identified restated for a stored robust run
        a = argparse.Namespace(**{**vars(a), "robust": stored.robust})
    fresh = _config_from_args(a)
    out = []
    for name in given:
        if name in _FLAG_FIELDS and _FLAG_FIELDS[name](fresh) != _FLAG_FIELDS[name](stored):
            out.append(f"--{name.replace('_', '-')} {_FLAG_FIELDS[name](fresh)!r} (stored: "
                       f"{_FLAG_FIELDS[name](stored)!r})")
    if "float64" in given and bool(a.float64) != bool(stored_x64):
        out.append(f"--float64 (stored run: x64 = {stored_x64})")
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    a = _parser().parse_args(argv)
    if a.float64:
        jax.config.update("jax_enable_x64", True)
    try:
        check_output_paths(out=a.out)         # the report's PNGs go beside it
        if a.resume:
            prev = read_gains_file(a.out)
            if "config" not in prev:
                raise GainsFileError(f"--resume: {a.out} holds no tuning configuration")
            cfg = TuneConfig.from_dict(prev["config"])
            bad = _resume_conflicts(argv, a, cfg, prev.get("x64", False))
            if bad:
                raise ValueError("--resume continues the stored configuration, but these "
                                 "options differ from it: " + "; ".join(bad)
                                 + ". Drop them, or start a new run with another --out")
        else:
            cfg = _config_from_args(a)
    except (GainsFileError, ValueError, TypeError, KeyError) as e:   # ParamsFileError too
        print(f"error: {e}", file=sys.stderr)
        return 2
    robust = f", robust {cfg.robust}" + (f" alpha {cfg.alpha}" if cfg.robust == "cvar" else "")
    robust = robust if cfg.robust else ""
    if cfg.learned:
        robust += (f", learned {cfg.learned} {cfg.learned_depth} x {cfg.learned_width} (lr "
                   f"{cfg.learned_lr}{', gains frozen' if cfg.freeze_gains else ''})")
    print(f"tuning mode {cfg.mode!r}, protocol {cfg.protocol!r}, {cfg.steps} steps, batch "
          f"{cfg.batch}{' (grid)' if cfg.grid else ''}{robust}, options "
          f"{cfg.options or '{}'} -> {a.out}", file=sys.stderr)
    try:
        payload = tune(cfg, a.out, resume=a.resume, progress=not a.no_progress)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (GainsFileError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not a.no_report:
        _report(cfg, payload, a.out)
    return 0


def _report(cfg: TuneConfig, payload: dict, out: str) -> None:
    from . import report
    cls, default = ((je.Gains, je.default_gains) if cfg.dims == 2
                    else (je.Gains3D, je.default_gains_3d))
    tuned = cls(*(payload["gains"][k] for k in cls._fields))
    start = default(cfg.mode)
    train = training_batch(cfg)
    params = cfg.params()
    ev = report.evaluation(cfg, train, start, tuned, tuned_options=payload["options"],
                           params=params)
    print(report.format_table(ev, lateral_tracked=cfg.track == "position"))
    stem = os.path.splitext(out)[0]
    extra = {"evaluation": ev}
    if cfg.protocol == "paper":
        s1 = report.stage1_gains(payload)
        trials = report.paper_trials(cfg, {"start": start, "pid_on_trial1": s1, "tuned": tuned})
        extra["trials"] = trials
        for name, t in trials.items():
            print(f"{name:>14}: trial 1 max|e_z| {t['trial1']['max_ez']:.3g} m, trial 2 max|e_z| "
                  f"{t['trial2']['max_ez']:.3g} m (rms {t['trial2']['rms_ez']:.3g} m)")
    if cfg.mode == "feedback":
        opt = {"start": cfg.options, "tuned": payload["options"]}
        mg = {name: report.margins_summary(cfg, g, ev["max_roll_heldout"].get(name), params,
                                           options=opt[name])
              for name, g in (("start", start), ("tuned", tuned))}
        extra["margins"] = mg
        print(report.format_margins(mg))
    where = f"{cfg.dims}-D {cfg.scenario}s, " if cfg.dims == 3 or cfg.scenario != "landing" \
        else ""
    pngs = [report.plot_loss(payload["loss_history"], stem + "_loss.png",
                             f"{where}{cfg.mode} mode, protocol {cfg.protocol}\noptions "
                             f"{cfg.options or '{}'}",
                             cfg.steps // 2 if cfg.protocol == "paper" else None,
                             label=report.loss_label(cfg)),
            report.plot_worst(cfg, tuned, ev["worst_heldout"], stem + "_worst.png",
                              params=params, options=payload["options"])]
    if cfg.learned:
        pngs.append(report.plot_learned_parts(cfg, tuned, ev["worst_heldout"],
                                              stem + "_learned.png", params=params,
                                              options=payload["options"]))
    write_json_atomic(out, {**payload, **extra})
    print("wrote " + ", ".join([out] + pngs))
    print("gains: " + ", ".join(f"{k}={v:.6g}" for k, v in payload["gains"].items()))


if __name__ == "__main__":
    sys.exit(main())
