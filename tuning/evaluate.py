"""Errors of a gains file on a set of landings, with the rollouts written out.

    python -m tuning.evaluate FILE [--cases CSV | --scenarios CSV] [--json OUT]
                              [--save-rollouts NPZ] [--params P.json] [--float64]

FILE's mode and options are honoured (a learned feed-forward's "learned" among them).
--cases: trajectories, columns z0,phi0,tf (one a row); --scenarios: divert landings
(docs/model.md section 11), columns z0,tf,y1,t_div (optional phi0); for a 3-D file (section
14) --cases z0,phi0,pitch0,tf and --scenarios z0,tf,x1,y1,t_div (optional phi0, pitch0;
the landing miss is then the horizontal one). Default: the
held-out set of FILE's training scenario (cell centres, never a training point). A bad row
exits 2 naming it and writes nothing. The JSON holds one "cases" entry per row (errors,
diverted landings' landing_miss_y, touchdown_speed, landed) and a summary; the NPZ float
arrays t, f1, f2, delta_coll, delta_roll, z_s, y_s, phi_s, z_h, y_h, phi_h of shape
(cases, samples), rows in the file's order, sample k at t = k dt, the inputs one sample
fewer, shorter cases padded at the end with NaN.
"""
from __future__ import annotations

import argparse
import functools
import json
import math
import sys

import jax
import numpy as np

import jaxemu as je
from jaxemu.engine.scenario import scenario_dims, scenario_type
from jaxemu.engine.simulation import checked_learned
from jaxemu.scenarios.divert import read_scenarios
from jaxemu.io.gainsfile import read_gains_file
from jaxemu.core.jsonio import check_output_paths, write_all
from jaxemu.core.components import check_finite
from jaxemu.core.options import (NUMERIC_OPTIONS, OPTIONS, STATIC_OPTIONS, Options,
                                  lateral_note)
from jaxemu.emulation.learned import as_learned, describe_options

from jaxemu.scenarios.divert3d import read_scenarios_3d

from .batches import default_ranges, read_cases
from .kinds import kind_of, scenario_kind
from .kinds3d import read_cases_3d

__all__ = ["evaluate_cases", "summarise", "rollout_arrays", "main", "NPZ_KEYS"]

CASE_KEYS = ("max_ez", "rms_ez", "max_ephi", "rms_ephi", "max_ey", "max_roll_h")
#: 3-D (docs/3d.md): the planar keys and the new channels' errors.
CASE_KEYS_3D = CASE_KEYS + ("max_ex", "max_etheta", "rms_etheta", "max_epsi", "rms_epsi",
                            "max_ehor", "max_pitch_h")
_COORDS = ("x", "y", "z", "phi", "theta", "psi")
#: The 3-D NPZ (SPEC 14's outputs): states n + 1 samples, inputs n.
NPZ_INPUTS_3D = ("f1", "f2", "f3", "f4", "n_yaw", "delta_coll", "delta_roll", "delta_pitch",
                 "delta_yaw")
NPZ_KEYS_3D = ("t",) + tuple(f"{c}_{s}" for s in "sh" for c in _COORDS) + NPZ_INPUTS_3D
LANDING_KEYS = ("landing_miss_y", "touchdown_speed", "landed")
NPZ_KEYS = ("t", "f1", "f2", "delta_coll", "delta_roll", "z_s", "y_s", "phi_s", "z_h", "y_h",
            "phi_h")


def _columns(cases):
    """The scenario columns of a batch (NumPy float64), in the CSV's names."""
    return kind_of(cases).to_columns(cases)


def _take(cases, cols, sl):
    return kind_of(cases).from_columns({k: v[sl] for k, v in cols.items()})


def _split(options: dict, gains, cases, keep_untrained: bool = False):
    """(hashable static options, numeric options as leaves, network) of `_opts(options)`: one
    compiled program serves every gains set, constants, numeric option and network of the
    same structure (the tuner's report evaluates its start and tuned gains with one). The
    eager checks `simulate` makes on concrete values run here, before the jit: finite gains,
    a network of the cases' dimension. An untrained network is dropped, as `simulate` drops
    it, unless `keep_untrained` (it then stays in the program, its correction exactly 0.0;
    why the numbers may still move by an ulp: `elide_untrained`)."""
    check_finite(gains, "gains")
    opts = _opts(options)
    learned = opts.pop("learned", None)
    # as simulate: an untrained one dropped, another dimension's refused
    learned = checked_learned(learned, elide=not keep_untrained, dims=scenario_dims(cases))
    o = Options.make(**opts)
    static = tuple((k, getattr(o, k)) for k in STATIC_OPTIONS)
    return static, {k: getattr(o, k) for k in NUMERIC_OPTIONS}, learned


@functools.partial(jax.jit, static_argnames=("mode", "n", "static"))
def _case_errors(tr, gains, params, numeric, learned, *, mode, n, static):
    keys = CASE_KEYS_3D if isinstance(gains, je.Gains3D) else CASE_KEYS
    e = jax.vmap(lambda t: je.simulate(t, gains, params, mode=mode, n_steps=n,
                                       observer=je.SaveMetrics(), learned=learned,
                                       **dict(static), **numeric))(tr)
    out = {**{k: getattr(e, k) for k in keys}, "diverged": e.diverged}
    rep = scenario_type(tr).landing(tr, e.final_spacecraft)
    if rep is not None:                     # a scenario with a landing check
        miss = rep.miss_y if hasattr(rep, "miss_y") else rep.miss   # 3-D: horizontal
        out.update(landing_miss_y=miss, touchdown_speed=rep.speed, landed=rep.landed)
    return out


def evaluate_cases(gains: je.Gains, cases, *, mode: str, options: dict,
                   params: je.Params | None = None, chunk: int = 512,
                   keep_untrained: bool = False) -> dict:
    """Per-case errors as NumPy arrays (CASE_KEYS, "diverged", and LANDING_KEYS for divert
    landings), in the order of `cases` (a batched `Trajectory` or `DivertLanding`), plus the
    scenario columns. `keep_untrained`: fly an untrained network in the program rather than
    drop it (the same numbers up to XLA's FMA contraction, an ulp; the tuner's report
    evaluates its start gains, with the run's untrained network, in the tuned gains'
    program)."""
    params = je.paper_params() if params is None else je.validate_params(params)
    static, numeric, learned = _split(options, gains, cases, keep_untrained)
    n = je.n_steps_for(cases.tf, dict(static)["dt"])
    cols = _columns(cases)
    m = len(cols["z0"])
    parts = [_case_errors(_take(cases, cols, slice(i, i + chunk)), gains, params, numeric,
                          learned, mode=mode, n=n, static=static) for i in range(0, m, chunk)]
    out = {k: np.concatenate([np.asarray(p[k]) for p in parts]) for k in parts[0]}
    out.update(cols)
    return out


@functools.partial(jax.jit, static_argnames=("mode", "n", "static", "keys"))
def _rollouts(tr, gains, params, numeric, learned, *, mode, n, static, keys):
    r = jax.vmap(lambda t: je.simulate(t, gains, params, mode=mode, n_steps=n, learned=learned,
                                       **dict(static), **numeric))(tr)
    return {k: getattr(r, k) for k in keys}


def rollout_arrays(gains: je.Gains, cases, *, mode: str, options: dict,
                   params: je.Params | None = None, chunk: int = 256) -> dict:
    """NPZ_KEYS arrays of shape (cases, samples): states n + 1 samples, inputs n, each case
    its own round(tf/dt) steps, padded at the end with NaN."""
    params = je.paper_params() if params is None else je.validate_params(params)
    static, numeric, learned = _split(options, gains, cases)
    dt = dict(static)["dt"]
    cols = _columns(cases)
    own = np.round(cols["tf"] / dt).astype(int)
    n = int(own.max())
    m = len(own)
    three = isinstance(gains, je.Gains3D)
    keys, inputs = ((NPZ_KEYS_3D, NPZ_INPUTS_3D) if three
                    else (NPZ_KEYS, ("f1", "f2", "delta_coll", "delta_roll")))
    out = {k: np.full((m, n + 1), np.nan) for k in keys}

    for i in range(0, m, chunk):
        got = _rollouts(_take(cases, cols, slice(i, i + chunk)), gains, params, numeric,
                        learned, mode=mode, n=n, static=static, keys=keys)
        for j in range(len(got["t"])):
            c = i + j
            for k, v in got.items():
                v = np.asarray(v[j], float)
                cnt = own[c] + 1 if v.shape[0] == n + 1 else own[c]
                out[k][c, :cnt] = v[:cnt]
    for k in inputs:
        out[k] = out[k][:, :n]
    return out


def _opts(options: dict) -> dict:
    """simulate's keywords of a gains file's options, defaults filled in, a learned
    feed-forward as its network (built once)."""
    opts = {**OPTIONS, **options}
    if opts.get("learned") is not None:
        opts["learned"] = as_learned(opts["learned"])
    return opts


def _num(x):
    """A JSON number, or null for a non-finite value (a diverged run)."""
    x = float(x)
    return x if math.isfinite(x) else None


def summarise(res: dict) -> dict:
    """Worst case and RMS over the cases that did not diverge (over all when every one did;
    `maxima_over` says how many), RMS of the per-case RMS (over all samples of equally long
    cases), plus the count of diverged runs (and of landed ones for diverts)."""
    ok = ~res["diverged"]
    s = {"n": int(len(res["max_ez"])), "diverged": int((~ok).sum()),
         "maxima_over": int(ok.sum()) if ok.any() else int(len(ok))}
    for k in (k for k in CASE_KEYS_3D if k in res):
        v = res[k][ok] if ok.any() else res[k]
        s[k] = float(np.max(v)) if k.startswith("max") else float(np.sqrt(np.mean(v**2)))
    if "landed" in res:
        s["landed"] = int(np.sum(res["landed"]))
        s["max_landing_miss_y"] = float(np.max(res["landing_miss_y"]))
        s["max_touchdown_speed"] = float(np.max(res["touchdown_speed"]))
    return s


def _default_cases(gf):
    """The held-out set of the file's training scenario kind and ranges."""
    cfg = gf.get("config", {})
    name = cfg.get("scenario", "landing")
    kind = scenario_kind(name if gf.get("dims", 2) == 2 else f"{name}3d")
    stored = cfg.get(kind.ranges_field)
    ranges = (kind.ranges_type.from_dict(stored) if stored is not None
              else default_ranges(gf["mode"]) if kind.name == "landing" else kind.ranges_type())
    return kind.heldout(ranges, None)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tuning.evaluate",
                                 description="Errors of a gains file on a set of landings.")
    ap.add_argument("file", help="gains file written by python -m tuning.tune")
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--cases", help="CSV with columns z0,phi0,tf (default: held-out grid)")
    src.add_argument("--scenarios", help="CSV of divert landings: z0,tf,y1,t_div[,phi0] (3-D "
                                          "file: z0,tf,x1,y1,t_div[,phi0,pitch0])")
    ap.add_argument("--json", dest="json_out", help="write per-case results and a summary here")
    ap.add_argument("--save-rollouts", help="write the rollouts' arrays here (NPZ)")
    ap.add_argument("--params", help="params file (docs/model.md section 12) of the plants")
    ap.add_argument("--float64", action="store_true", help="run in double precision")
    args = ap.parse_args(argv)
    if args.float64:
        jax.config.update("jax_enable_x64", True)
    try:
        gf, params, cases, options = _inputs(args)
    except ValueError as e:                     # GainsFileError, ParamsFileError too
        print(f"error: {e}", file=sys.stderr)
        return 2
    res = evaluate_cases(gf["gains"], cases, mode=gf["mode"], options=options, params=params)
    summ = summarise(res)
    print(f"{args.file}: mode {gf['mode']}, options {describe_options(options) or '{}'}, "
          f"{summ['n']} cases")
    print("  max|e_z| {max_ez:.4g} m   rms e_z {rms_ez:.4g} m   max|e_phi| {max_ephi:.4g} rad"
          "   rms e_phi {rms_ephi:.4g} rad   max|e_y| {max_ey:.4g} m   diverged {diverged}"
          .format(**summ) + _excluded(summ))
    if "max_etheta" in summ:
        print("  max|e_theta| {max_etheta:.4g} rad   max|e_psi| {max_epsi:.4g} rad   max|e_x| "
              "{max_ex:.4g} m   max horizontal {max_ehor:.4g} m".format(**summ))
    note = lateral_note(options, "max|e_x|, max|e_y|, max horizontal" if "max_etheta" in summ
                        else "max|e_y|")
    if note:
        print("  " + note)
    if "landed" in summ:
        miss = ("horizontal miss" if "max_etheta" in summ else "|y_s(tf) - y1|")
        print(f"  landed {{landed}} of {{n}}   max {miss} {{max_landing_miss_y:.3g}} m   max "
              "touchdown speed {max_touchdown_speed:.3g} m/s".format(**summ) + _excluded(summ))
    writes = []
    if args.save_rollouts:
        arrays = rollout_arrays(gf["gains"], cases, mode=gf["mode"], options=options,
                                params=params)
        writes.append((args.save_rollouts, lambda f: np.savez(f, **arrays), True))
    if args.json_out:
        payload = {"cases": _case_rows(res, summ["n"]), "summary": summ}
        writes.append((args.json_out,
                       lambda f: json.dump(payload, f, indent=1, allow_nan=False), False))
    write_all(writes)                           # all outputs or none
    for path, _, _ in writes:
        print("wrote", path)
    return 0


def _excluded(summ) -> str:
    """The words that say a summary's maxima leave the diverged runs out."""
    d = summ["diverged"]
    if d == 0 or d == summ["n"]:
        return "" if d == 0 else " (every run diverged: maxima over all)"
    return f" (maxima over the {summ['n'] - d} runs that did not diverge)"


def _case_rows(res, n) -> list:
    cols = [k for k in ("z0", "phi0", "pitch0", "tf", "x1", "y1", "t_div") if k in res]
    keys = tuple(k for k in CASE_KEYS_3D if k in res) + (LANDING_KEYS if "landed" in res else ())
    return [{**{k: float(res[k][i]) for k in cols},
             **{k: (bool(res[k][i]) if k == "landed" else _num(res[k][i])) for k in keys},
             "diverged": bool(res["diverged"][i])} for i in range(n)]


def _inputs(args):
    """(gains file, params, cases, options), every input and output path checked before any
    work (ValueError naming the option, the file and the row)."""
    from jaxemu.io.paramsfile import load_params_file
    check_output_paths(json=args.json_out, save_rollouts=args.save_rollouts)
    gf = read_gains_file(args.file)
    params = load_params_file(args.params)["params"] if args.params else je.paper_params()
    three = gf["dims"] == 3
    if args.scenarios or args.cases:
        _check_dims_of_csv(args.scenarios or args.cases, three, args.file)
    if args.scenarios:
        cases = (read_scenarios_3d if three else read_scenarios)(args.scenarios,
                                                                g_s=float(params.g_s))
    elif args.cases:
        cases = read_cases_3d(args.cases) if three else read_cases(args.cases)
    else:
        cases = _default_cases(gf)
    options = dict(gf["options"])
    need = scenario_type(cases).required_reference
    if need is not None and options.get("reference", OPTIONS["reference"]) != need:
        raise ValueError(f"{args.file} was not made for {kind_of(cases).name} scenarios: "
                         f"they need reference={need!r} (its options: "
                         f"{describe_options(options)})")
    return gf, params, cases, options

_ONLY_3D = ("pitch0", "x1")


def _check_dims_of_csv(path: str, three: bool, gains_path: str) -> None:
    """A planar gains file refuses 3-D cases (a pitch0 or x1 column) rather than ignoring the
    column (a 3-D file's readers refuse a planar header themselves)."""
    import csv
    try:
        with open(path, newline="") as f:
            header = [h.strip() for h in next(csv.reader(f), [])]
    except OSError:
        return                                  # the reader reports it
    extra = [c for c in _ONLY_3D if c in header]
    if extra and not three:
        raise ValueError(f"{path} holds 3-D cases (columns {extra}) but {gains_path} is a "
                         "planar gains file: tune with --dims 3 for them")


if __name__ == "__main__":
    sys.exit(main())
