"""Command line of the Monte-Carlo runner.

    python -m jaxemu.montecarlo --n N [--seed S] [--mode M] [--gains FILE] [--chunk C]
                                [--json OUT] [--plot PNG] [--preset paper|mars] [--float64]
                                [--campaign DIR [--coordinator HOST:PORT --num-processes P
                                 --process-id I | --distributed]]

A gains file's mode and options (`simulate` keywords, a learned feed-forward's "learned"
among them) are honoured. A 3-D gains file ("dims": 3, docs/3d.md) runs 3-D landings of
`ScenarioDist3D` (the preset's ranges and spreads, pitch0 and the 3-D constants' spreads
added), reported with the 3-D metric names, and with --scenario divert 3-D divert landings
of `DivertRanges3D`'s defaults; what is planar only there (--drift, --spread identified,
--adapt other than none) is refused with the flag named; a learned feed-forward there is the
3-D layer's. Bad arguments exit 2 and
write nothing. With --campaign, the run is split into chunk files of --chunk scenarios in
DIR (`jaxemu.montecarlo.campaign`): a rerun computes only the missing ones, and several
processes (jax.distributed) share them; process 0 prints and writes the summary.
"""
from __future__ import annotations

import argparse
import os
import sys

import jax
from tqdm import tqdm

from ..emulation.laws import MODES, default_gains
from ..io.gainsfile import GainsFileError, load_gains_file
from ..core.jsonio import check_output_paths, png_path, write_json_atomic
from ..core.options import lateral_note
from ..core.params import mars_params, paper_params
from ..scenarios.landing import ScenarioDist, mars_dist
from ..scenarios.landing3d import ScenarioDist3D
from ..montecarlo.runner import monte_carlo, worst
from ..emulation.learned import describe_options


def _params_json(params):
    from ..io.paramsfile import params_to_json
    return params_to_json(params)

__all__ = ["main", "parser"]


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m jaxemu.montecarlo",
                                 description="Monte-Carlo of the emulation error.")
    ap.add_argument("--n", type=int, required=True, help="number of scenarios")
    ap.add_argument("--seed", type=int, default=0, help="PRNG seed")
    ap.add_argument("--mode", choices=MODES, default=None,
                    help="stick law (default: the gains file's, else feedback)")
    ap.add_argument("--gains", help="gains file from python -m tuning.tune (its mode and "
                                    "options are used); default: default_gains(mode)")
    ap.add_argument("--chunk", type=int, help="scenarios per chunk (memory bound)")
    ap.add_argument("--json", dest="json_out", help="write the summary here")
    ap.add_argument("--plot", help="write histogram/CDF/error-vs-input PNG here")
    ap.add_argument("--preset", choices=("paper", "mars"), default="paper",
                    help="paper: Earth constants; mars: Mars gravity, bounded thrust, tf 25-40 s")
    ap.add_argument("--float64", action="store_true", help="run in double precision")
    ap.add_argument("--scenario", choices=("landing", "divert"), default="landing",
                    help="landing trajectories, or divert landings (docs/model.md section 11) "
                         "over t_div and y1 (jaxemu.DivertRanges; with a 3-D gains file section "
                         "14's over t_div, x1 and y1, jaxemu.DivertRanges3D); needs a gains file "
                         "with reference spacecraft")
    ap.add_argument("--params", help="params file (docs/model.md section 12) of the nominal plants")
    ap.add_argument("--spread", choices=("uniform", "identified"), default="uniform",
                    help="plants: the default uniform relative spreads, or drawn from the "
                         "params file's identified mean and covariance")
    ap.add_argument("--drift", action="store_true",
                    help="time-varying helicopters: c_atm drifting by up to --drift-c-atm and "
                         "rotor thrust sagging by up to --drift-sag over each landing "
                         "(jaxemu.DriftRanges, jaxemu.plants.disturbance.PlantDrift)")
    ap.add_argument("--drift-c-atm", type=float, default=0.05, metavar="REL",
                    help="with --drift: c_atm_drift ~ U(-REL, REL)")
    ap.add_argument("--drift-sag", type=float, default=0.05, metavar="REL",
                    help="with --drift: thrust_sag ~ U(0, REL)")
    ap.add_argument("--adapt", choices=("none", "disturbance", "parameters"),
                    help="override the gains file's adaptation (option adapt; its tuned "
                         "adapt_gains are kept)")
    ap.add_argument("--campaign", metavar="DIR",
                    help="chunked, resumable run in DIR (chunk files of --chunk scenarios, "
                         "default 4096)")
    ap.add_argument("--coordinator", metavar="HOST:PORT",
                    help="jax.distributed coordinator (also $JAXEMU_COORDINATOR)")
    ap.add_argument("--num-processes", type=int, help="processes in all ($JAXEMU_NUM_PROCESSES)")
    ap.add_argument("--process-id", type=int, help="this process ($JAXEMU_PROCESS_ID)")
    ap.add_argument("--distributed", action="store_true",
                    help="jax.distributed.initialize() detecting the cluster (SLURM, ...)")
    return ap


def _distributed(a):
    """(process index, process count), initialising jax.distributed when asked to."""
    coord = a.coordinator or os.environ.get("JAXEMU_COORDINATOR")
    num = a.num_processes if a.num_processes is not None else os.environ.get(
        "JAXEMU_NUM_PROCESSES")
    pid = a.process_id if a.process_id is not None else os.environ.get("JAXEMU_PROCESS_ID")
    if coord or num is not None or pid is not None:
        if not (coord and num is not None and pid is not None):
            raise ValueError("several processes need --coordinator, --num-processes and "
                             "--process-id together (or $JAXEMU_COORDINATOR, "
                             "$JAXEMU_NUM_PROCESSES, $JAXEMU_PROCESS_ID)")
        num, pid = int(num), int(pid)
        if not (num >= 1 and 0 <= pid < num):
            raise ValueError(f"--process-id must be in [0, {num}), got {pid}")
        if num > 1:
            jax.distributed.initialize(coordinator_address=coord, num_processes=num,
                                       process_id=pid)
    elif a.distributed:
        jax.distributed.initialize()
    return jax.process_index(), jax.process_count()


class _Bar:
    """The Monte-Carlo progress bar (tqdm) on stderr: `progress(done, n)` after each chunk."""

    def __init__(self):
        self.bar = None

    def __call__(self, done, n):
        if self.bar is None:
            self.bar = tqdm(total=n, unit="scenario", file=sys.stderr, leave=True)
        self.bar.update(done - self.bar.n)
        if done >= n:
            self.bar.close()


def _inputs(a) -> dict:
    """The run's inputs from the command line, checked (ValueError/GainsFileError), the
    output paths before any work."""
    check_output_paths(json=a.json_out, plot=a.plot and png_path(a.plot),
                       campaign=a.campaign, folders=("campaign",))
    if a.n <= 0:
        raise ValueError(f"--n must be a positive integer, got {a.n}")
    if a.chunk is not None and a.chunk <= 0:
        raise ValueError(f"--chunk must be a positive integer, got {a.chunk}")
    opts, three = {}, False
    if a.gains:
        gf = load_gains_file(a.gains)
        three = gf["dims"] == 3
        gains, mode, opts = gf["gains"], gf["mode"], dict(gf["options"])
        if three:
            _refuse_planar_only(a, opts)
        if a.mode and a.mode != mode:
            raise ValueError(f"--mode {a.mode} differs from the gains file's mode {mode}")
    else:
        mode = a.mode or "feedback"
        gains = default_gains(mode)
    params = mars_params() if a.preset == "mars" else paper_params()
    spread = None
    if a.params:
        from ..io.paramsfile import load_params_file
        pf = load_params_file(a.params)
        params = pf["params"]
        if a.spread == "identified":
            from ..scenarios.spread import spread_from_file
            spread = spread_from_file(pf)
    elif a.spread == "identified":
        raise ValueError("--spread identified needs --params FILE (an identified model)")
    dist = mars_dist() if a.preset == "mars" else ScenarioDist()
    if three:
        dist = ScenarioDist3D.from_planar(dist)
    drift = None
    if a.drift:
        from ..scenarios.landing import DriftRanges
        drift = DriftRanges(a.drift_c_atm, a.drift_sag).check()
    elif (a.drift_c_atm, a.drift_sag) != (0.05, 0.05):
        raise ValueError("--drift-c-atm / --drift-sag need --drift")
    if a.adapt is not None:
        opts["adapt"] = a.adapt
        from ..io.gainsfile import check_file_options
        check_file_options(opts, 3 if three else 2)
    divert = None
    if a.scenario == "divert":
        from ..scenarios.divert import DivertRanges
        from ..scenarios.divert3d import DivertRanges3D
        ranges = DivertRanges3D if three else DivertRanges
        divert = ranges().check(float(params.g_s))          # the envelope on this plant
        if opts.get("reference") != "spacecraft":
            raise ValueError("--scenario divert needs a gains file tuned with reference "
                             "'spacecraft' (a divert has no desired trajectory)")
    return dict(gains=gains, mode=mode, opts=opts, params=params, spread=spread, dist=dist,
                drift=drift, divert=divert)


def _refuse_planar_only(a, opts: dict) -> None:
    """ValueError naming the flag (or the gains file's option) a 3-D Monte-Carlo lacks."""
    flags = [("--drift", a.drift),
             ("--spread identified", a.spread == "identified"),
             (f"--adapt {a.adapt}", a.adapt not in (None, "none"))]
    for flag, given in flags:
        if given:
            raise ValueError(f"{flag} is planar only: Monte-Carlo of a 3-D gains file "
                             f"({a.gains}) does not have it (docs/3d.md)")
    for k, default in (("adapt", "none"), ("trim", "model")):
        if opts.get(k, default) != default:
            raise ValueError(f"the gains file {a.gains} has option '{k}', planar only: a 3-D "
                             "Monte-Carlo does not have it (docs/3d.md)")


def _gains_json(gains) -> dict:
    return dict(zip(type(gains)._fields, map(float, gains)))


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    if a.float64:
        jax.config.update("jax_enable_x64", True)
    try:
        inp = _inputs(a)
    except (GainsFileError, ValueError) as e:               # ParamsFileError is a ValueError
        print(f"error: {e}", file=sys.stderr)
        return 2
    res = _run(a, **inp)
    if isinstance(res, int):                                # an exit code
        return res
    _report(a, res, **inp)
    return 0


def _run(a, *, gains, mode, opts, params, spread, dist, drift, divert):
    """The Monte-Carlo run (or this process's share of a campaign): a result, or an exit code."""
    campaign = bool(a.campaign)
    try:
        if not campaign and (a.coordinator or a.distributed or a.num_processes is not None
                             or os.environ.get("JAXEMU_COORDINATOR")):
            raise ValueError("several processes need --campaign DIR (the chunks they share)")
        rank, count = _distributed(a) if campaign else (0, 1)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    key = jax.random.PRNGKey(a.seed)
    if campaign:
        from ..montecarlo.campaign import CampaignError, run_campaign
        config = {"n": a.n, "seed": a.seed, "mode": mode, "preset": a.preset,
                  "gains": _gains_json(gains), "options": opts,
                  "dist": dist.to_dict(), "float64": bool(a.float64),
                  "scenario": a.scenario, "params": a.params and _params_json(params),
                  "spread": a.spread, "drift": drift and drift.to_dict()}
        if isinstance(dist, ScenarioDist3D):
            config["dims"] = 3                      # planar manifests stay as they were
        try:
            res = run_campaign(a.campaign, config, key, a.n, gains, chunk=a.chunk or 4096,
                               process_index=rank, process_count=count, mode=mode,
                               params=params, dist=dist, divert=divert, spread=spread,
                               drift=drift, **opts)
        except CampaignError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        if res is None:
            return 0
    else:
        res = monte_carlo(key, a.n, gains, mode=mode, params=params, dist=dist, chunk=a.chunk,
                          progress=_Bar(), divert=divert, spread=spread, drift=drift, **opts)
    return res


def _report(a, res, *, gains, mode, opts, params, spread, dist, drift, divert):
    """The summary table, and the JSON and plot outputs."""
    s, info, campaign = res.summary, res.info, bool(a.campaign)
    shown = describe_options(opts) or '{}'          # a network as its one-line summary
    three = isinstance(dist, ScenarioDist3D)
    kind = "3-D scenarios" if three else "scenarios"
    if campaign:
        print(f"{a.n} {kind} ({a.preset} preset, mode {mode}, options {shown}), "
              f"campaign {a.campaign}: {info['chunks']} chunks of {info['chunk']}, "
              f"{info['processes']} process(es); this process computed "
              f"{info['scenarios_this_process']} scenarios in "
              f"{info['seconds_this_process']:.2f} s")
    else:
        print(f"{a.n} {kind} ({a.preset} preset, mode {mode}, options {shown}), "
              f"{info['steps']} steps each, {info['devices']} device(s): "
              f"{info['seconds']:.2f} s (+{info['compile_seconds']:.1f} s compile), "
              f"{info['trajectory_steps_per_second']:.3g} trajectory-steps/s")
    c = s["count"]
    over = (f"   (over the {c['n'] - c['diverged']} of {c['n']} runs that did not diverge)"
            if 0 < c["diverged"] < c["n"] else "")
    print(f"{'metric':>20} {'mean':>10} {'std':>10} {'p50':>10} {'p90':>10} {'p99':>10} "
          f"{'max':>10}" + over)
    for k in s:                                 # the planar, 3-D or divert metrics run
        if k == "count" or s[k] is None:
            continue
        print(f"{k:>20} " + " ".join(f"{s[k][q]:>10.4g}" for q in ("mean", "std", "p50", "p90",
                                                                  "p99", "max")))
    c = s["count"]
    print(f"diverged {c['diverged']}; max|e_z| within 0.1 m: {c['within_0.1m']}, 1 m: "
          f"{c['within_1m']}, 5 m: {c['within_5m']} of {c['n']}"
          + (f"; landed {c['landed']}" if "landed" in c else ""))
    note = lateral_note(opts, ", ".join(k for k in ("max_ex", "max_ey", "max_ehor")
                                        if s.get(k) is not None))
    if note:
        print(note)
    if a.json_out:
        by = ("max_ehor" if three else "max_ey") if divert else "max_ez"
        out = {"summary": s, "worst": worst(res, by=by),
               "info": info, "preset": a.preset, "scenario": a.scenario,
               "seed": a.seed, "gains": _gains_json(gains),
               "options": opts, "dist": dist.to_dict(),
               "drift": drift and drift.to_dict()}
        if three:
            out["dims"] = 3
        write_json_atomic(a.json_out, out)
        print("wrote", a.json_out)
    if a.plot:
        from ..io.plots import plot_monte_carlo
        print("wrote", plot_monte_carlo(res.metrics, res.inputs, a.plot,
                                        f"{a.n} {'3-D ' * three}"
                                        f"{'divert landings' if divert else 'landings'}, "
                                        f"{a.preset} "
                                        f"preset, mode {mode}: emulation error"))
