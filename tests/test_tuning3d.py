"""The 3-D tuning path (docs/3d.md): `TuneConfig(dims=3)`, the 3-D scenario kinds, the gains
file's "dims": 3, and the command lines on a 3-D file (tune, evaluate, margins): a tiny run
on short landings, its file replayed by `jaxemu.simulate`, evaluate's NPZ against the
rollouts it stores, and every dimension mismatch refused with a message; and the 3-D divert
tuner (`--dims 3 --scenario divert`): a tiny run with its report, evaluate --scenarios against
`simulate`, --resume, and the refusals of what it lacks."""
import json
import subprocess

import numpy as np
import pytest

import jaxemu as je
from jaxemu.io.gainsfile import GainsFileError, read_gains_file, write_gains_file
from jaxemu.scenarios.divert3d import DivertRanges3D
from jaxemu.scenarios.landing3d import Ranges3D
from tuning.config import TuneConfig
from tuning.kinds3d import read_cases_3d
from conftest import run_main

SHORT = Ranges3D(z0=(-8.0, -4.0), phi0=(-0.3, 0.3), tf=(2.0, 3.0), pitch0=(-0.3, 0.3))


def _run(capsys, module, *args):
    """`python -m MODULE ARGS` (tuning.evaluate, jaxemu.margins) run in this process: its exit
    code and what it printed (the entry points' own start is test_package's)."""
    import importlib
    name = {"jaxemu.margins": "jaxemu.cli.margins"}.get(module, module)
    main = importlib.import_module(name).main
    return subprocess.CompletedProcess([module, *args], *run_main(main, args, capsys))


LANDING_ARGV = ["--dims", "3", "--mode", "feedback", "--steps", "2", "--batch", "3", "--z0",
                "-8", "-4", "--tf", "2", "3", "--phi0", "-0.3", "0.3", "--pitch0", "-0.3", "0.3",
                "--robust", "cvar", "--alpha", "0.5", "--no-progress", "--checkpoint-every",
                "1", "--no-report", "--catch-up", "3", "--scales", "fixed"]


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    """One 2-step robust (CVaR) `tune --dims 3` on short landings, in this process (the tests
    after it reuse its compiled programs)."""
    from tuning.tune import main
    out = tmp_path_factory.mktemp("t3d") / "g3.json"
    assert main(LANDING_ARGV + ["--out", str(out)]) == 0
    return out, None


def test_config_round_trip_and_refusals():
    cfg = TuneConfig(mode="feedback", dims=3, ranges3d=SHORT,
                     options={"reference": "spacecraft"})
    assert cfg.kind.name == "landing3d" and cfg.scenario_ranges == SHORT
    assert TuneConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert "dims" not in TuneConfig(mode="feedback").to_dict()     # planar files unchanged
    for kw, match in ((dict(robust="mean", spread="identified"), "--spread identified"),
                      (dict(protocol="paper", steps=4), "protocol 'paper'"),
                      (dict(options={"adapt": "disturbance"}), "--adapt"),
                      (dict(dims=4), "dims must be 2 or 3")):
        with pytest.raises(ValueError, match=match):
            TuneConfig(mode="feedback", **{"dims": 3, **kw})


def test_3d_batches_are_feasible_and_held_out_apart():
    from tuning.kinds import scenario_kind
    k = scenario_kind("landing3d")
    import jax
    train = k.train(jax.random.PRNGKey(0), 40, SHORT)
    held = k.heldout(SHORT, train)
    for b in (train, held):
        z0, tf, pitch = (np.asarray(getattr(b, f)) for f in ("z0", "tf", "pitch0"))
        assert np.all(6 * np.abs(z0) / tf**2 <= SHORT.amax + 1e-9)
        assert np.all((pitch >= -0.3) & (pitch <= 0.3)) and np.ptp(pitch) > 0.2
    T = np.stack([np.asarray(getattr(train, f)) for f in ("z0", "phi0", "pitch0", "tf")], 1)
    H = np.stack([np.asarray(getattr(held, f)) for f in ("z0", "phi0", "pitch0", "tf")], 1)
    assert not np.any(np.all(np.abs(H[:, None] - T[None]) < 1e-9, axis=-1))


def test_gains_file_records_the_dimension(tmp_path):
    g = je.default_gains_3d("feedback")._replace(d2=0.25)
    p = tmp_path / "g.json"
    write_gains_file(str(p), "feedback", g, {"reference": "spacecraft"})
    raw = json.loads(p.read_text())
    assert raw["dims"] == 3 and list(raw["gains"]) == list(je.Gains3D._fields)
    back = read_gains_file(str(p))
    assert back["gains"] == g and isinstance(back["gains"], je.Gains3D)
    raw.pop("dims")
    p.write_text(json.dumps(raw))
    with pytest.raises(GainsFileError, match='needs "dims": 3'):
        read_gains_file(str(p))
    raw["dims"] = 3
    raw["gains"] = {k: 0.0 for k in je.Gains._fields}
    p.write_text(json.dumps(raw))
    with pytest.raises(GainsFileError, match="lack"):
        read_gains_file(str(p))


def test_tune_writes_a_3d_file_that_simulate_replays(tuned, x64):
    out, stdout = tuned
    gf = read_gains_file(str(out))
    assert gf["dims"] == 3 and gf["mode"] == "feedback" and gf["options"]["catch_up"] == 3
    assert gf["gains"] != je.default_gains_3d("feedback")           # the steps moved them
    cfg = TuneConfig.from_dict(json.loads(out.read_text())["config"])
    assert cfg.dims == 3 and cfg.ranges3d.pitch0 == (-0.3, 0.3)
    tr = je.landing_trajectory_3d(-6.0, 0.1, -0.2, 2.5)
    r = je.simulate(tr, gf["gains"], je.paper_params(), mode=gf["mode"], **gf["options"])
    assert int(r.status) == 0 and float(je.tracking_errors(r).max_ez) < 0.5   # 2 steps only


def test_robust_3d_draws_fresh_scenarios_and_plants_and_resumes_exactly(tuned, tmp_path):
    """`--robust` in 3-D: each step's batch is fresh (scenarios with their pitch0, the planar
    constants and the 3-D ones of ScenarioDist3D's spreads: k14 .. k17 +-10 %, k_qz and x_u
    +-20 %), the planar draws are the planar robust batch's, and a run stopped after one
    step and resumed ends bit for bit where the fixture's run ended."""
    from tuning.loop import robust_batch, tune
    raw = json.loads(tuned[0].read_text())
    cfg = TuneConfig.from_dict(raw["config"])
    assert cfg.robust == "cvar" and raw["config"]["loss"]["cvar_alpha"] == 0.5
    p = je.paper_params()
    (t1, (pl1, nom)), (t2, _) = robust_batch(cfg, 1, p), robust_batch(cfg, 2, p)
    assert isinstance(t1, je.Trajectory3D) and nom == p
    assert not np.array_equal(np.asarray(t1.pitch0), np.asarray(t2.pitch0))
    assert np.all(np.abs(np.asarray(t1.pitch0)) <= 0.3) and np.all(np.asarray(t1.tf) <= 3.0)
    for name, spread in (("k14", 0.1), ("k17", 0.1), ("k_qz", 0.2), ("x_u", 0.2),
                         ("m_h", None)):
        rel = np.asarray(getattr(pl1, name)) / float(getattr(p, name))
        assert rel.shape == (3,) and np.std(rel) > 0, name
        if spread is not None:
            assert np.all(np.abs(rel - 1) <= spread), (name, rel)
    planar = TuneConfig(mode="feedback", robust="cvar", alpha=0.5, batch=3, seed=cfg.seed,
                        ranges=je.Ranges(z0=(-8.0, -4.0), phi0=(-0.3, 0.3), tf=(2.0, 3.0)))
    t1p, (pl1p, _) = robust_batch(planar, 1, p)
    for k in ("z0", "phi0", "tf"):
        np.testing.assert_array_equal(np.asarray(getattr(t1, k)), np.asarray(getattr(t1p, k)))
    from jaxemu.scenarios.landing import UNCERTAIN
    for k in UNCERTAIN:
        np.testing.assert_array_equal(np.asarray(getattr(pl1, k)), np.asarray(getattr(pl1p, k)))
    # diverts: fresh DivertLanding3D's inside their ranges, the same perturbed plants
    from jaxemu.scenarios.divert3d import DivertLanding3D
    dcfg = TuneConfig(mode="feedback", dims=3, scenario="divert", robust="mean", batch=3,
                      seed=cfg.seed, divert_ranges3d=DIVERT_RANGES,
                      options={"reference": "spacecraft", "inversion": "coupled",
                               "track": "position"})
    (d1, (dp1, _)), (d2, _) = robust_batch(dcfg, 1, p), robust_batch(dcfg, 2, p)
    assert isinstance(d1, DivertLanding3D) and np.asarray(d1.tf).shape == (3,)
    assert not np.array_equal(np.asarray(d1.x1), np.asarray(d2.x1))
    assert np.all(np.hypot(np.asarray(d1.x1), np.asarray(d1.y1)) <= 6.0 + 1e-6)
    np.testing.assert_array_equal(np.asarray(dp1.m_h), np.asarray(pl1.m_h))
    part = str(tmp_path / "part.json")
    tune(cfg, part, progress=False, stop_after=1)
    resumed = tune(cfg, part, progress=False, resume=True)
    assert resumed["gains"] == raw["gains"] and resumed["loss_history"] == raw["loss_history"]


def test_the_yaw_scale_weighs_the_yaw_term_alone():
    """LossConfig.psi_scale replaces phi_scale on the 3-D yaw term only: the loss changes by
    mean((psi_h - psi_s)^2) (1/psi_scale^2 - 1/phi_scale^2), that mean taken by NumPy from the
    stored rollout; None leaves the loss as it was; a planar run refuses the option."""
    from tuning.loss import LossConfig, trajectory_losses
    tr = je.landing_trajectory_3d(np.array([-8.0, -5.0]), np.array([0.2, -0.1]),
                                  np.array([-0.2, 0.25]), 2.0)
    g, p = je.default_gains_3d("feedback"), je.paper_params()
    e = je.simulate(tr, g, p, mode="feedback", observer=je.SaveMetrics())
    r = je.simulate(tr, g, p, mode="feedback")
    mse_psi = np.mean((np.asarray(r.psi_h) - np.asarray(r.psi_s)) ** 2, axis=1)
    base = trajectory_losses(e, LossConfig(phi_scale=0.005))
    np.testing.assert_array_equal(np.asarray(base), np.asarray(
        trajectory_losses(e, LossConfig(phi_scale=0.005, psi_scale=None))))
    yaw = trajectory_losses(e, LossConfig(phi_scale=0.005, psi_scale=0.05))
    np.testing.assert_allclose(np.asarray(base - yaw),
                               mse_psi * (1 / 0.005**2 - 1 / 0.05**2), rtol=1e-3)
    with pytest.raises(ValueError, match="needs --dims 3"):
        TuneConfig(mode="feedback", loss=LossConfig(psi_scale=0.05))


def test_report_pieces_in_3d(tuned):
    """The report's table has the 3-D columns and its margins cover the four loops (the
    full report runs the 315-case held-out set: docs/3d.md's runs, not the suite)."""
    from tuning import report
    from tuning.evaluate import evaluate_cases, summarise
    out, _ = tuned
    gf = read_gains_file(str(out))
    cfg = TuneConfig.from_dict(json.loads(out.read_text())["config"])
    cases = je.landing_trajectory_3d(np.array([-6.0, -5.0]), np.array([0.1, -0.2]),
                                     np.array([-0.2, 0.25]), np.array([2.5, 2.0]))
    s = summarise(evaluate_cases(gf["gains"], cases, mode="feedback", options=gf["options"]))
    ev = {n: {"train": s, "heldout": s} for n in ("start", "tuned")}
    table = report.format_table(ev)
    assert "max|e_theta|" in table and "max|e_psi|" in table and f"{s['max_etheta']:.4g}" in table
    assert report.format_table(ev, lateral_tracked=False) == (
        table + "\nmax|e_xy|: lateral distance helicopter - spacecraft, not emulated with track "
        "'attitude' (the default; `tune --track position` emulates it: docs/divert.md)")
    mg = report.margins_summary(cfg, gf["gains"], 0.3)
    assert set(mg["hover"]) == {"height", "roll", "pitch", "yaw"}


def test_evaluate_a_3d_file_on_cases_with_json_and_npz(tuned, tmp_path, capsys):
    out, _ = tuned
    csv = tmp_path / "cases.csv"
    csv.write_text("z0,phi0,pitch0,tf\n-6,0.1,-0.2,2.5\n-5,-0.2,0.25,2.0\n")
    js, npz = tmp_path / "e.json", tmp_path / "r.npz"
    r = _run(capsys, "tuning.evaluate", str(out), "--cases", str(csv), "--json", str(js),
             "--save-rollouts", str(npz))
    assert r.returncode == 0, r.stderr
    assert "max|e_theta|" in r.stdout
    cases = json.loads(js.read_text())["cases"]
    assert [c["pitch0"] for c in cases] == pytest.approx([-0.2, 0.25], rel=1e-7)   # float32
    a = np.load(npz)
    for k in ("t", "x_s", "psi_h", "f4", "n_yaw", "delta_pitch", "delta_yaw"):
        assert k in a.files
    assert a["z_h"].shape == (2, 251) and a["f1"].shape == (2, 250)
    assert np.isnan(a["z_h"][1, 201:]).all() and not np.isnan(a["z_h"][1, :201]).any()
    gf = read_gains_file(str(out))
    sim = je.simulate(read_cases_3d(str(csv)), gf["gains"], je.paper_params(),
                      mode=gf["mode"], **gf["options"])
    np.testing.assert_allclose(a["theta_h"][0], sim.theta_h[0], atol=1e-6)
    m = _run(capsys, "jaxemu.margins", str(out))
    assert m.returncode == 0 and "pitch" in m.stdout and "yaw" in m.stdout, m.stderr


@pytest.mark.parametrize("header, which, match", [
    ("z0,phi0,tf\n-6,0.1,2.5\n", "3d", "z0,phi0,pitch0,tf"),
    ("z0,phi0,pitch0,tf\n-6,0.1,0.1,2.5\n", "planar", "3-D cases"),
    ("z0,phi0,pitch0,tf\n-3000,0.1,0.1,2\n", "3d", "row 1: infeasible"),
])
def test_evaluate_refuses_a_dimension_mismatch(tuned, tmp_path, capsys, header, which, match):
    out, _ = tuned
    if which == "planar":
        out = tmp_path / "g2.json"
        write_gains_file(str(out), "feedback", je.default_gains("feedback"), {})
    csv = tmp_path / "c.csv"
    csv.write_text(header)
    r = _run(capsys, "tuning.evaluate", str(out), "--cases", str(csv), "--json",
             str(tmp_path / "x.json"))
    assert r.returncode == 2 and match in r.stderr and not (tmp_path / "x.json").exists()


# ------------------------------------------------------------------ 3-D diverts (issue 18)

DIVERT_RANGES = DivertRanges3D(z0=(-12.0, -6.0), tf=(4.0, 4.0), distance=(0.0, 6.0))
DIVERT_ARGV = ["--dims", "3", "--scenario", "divert", "--mode", "feedback", "--reference",
               "spacecraft", "--inversion", "coupled", "--track", "position", "--z0", "-12",
               "-6", "--tf", "4", "4", "--distance", "0", "6", "--steps", "3", "--batch", "2",
               "--lr", "0.001", "--no-progress", "--learned", "mlp", "--learned-width", "4",
               "--learned-depth", "1", "--learned-lr", "0.01", "--scales", "fixed"]


@pytest.fixture(scope="module")
def tuned_divert(tmp_path_factory):
    """One 3-step `tune --dims 3 --scenario divert --learned mlp` (a 34-4-4 network of the
    3-D layer trained with the gains) on 4 s diverts, in this process, with its report (the
    324 held-out diverts, margins, the worst case's PNG and the learned correction's): the
    costliest fixture
    here (~100 s on the 2-core machine, two gradient compiles); the tests after it reuse its
    compiled programs."""
    from tuning.tune import main
    out = tmp_path_factory.mktemp("d3d") / "d3.json"
    assert main(DIVERT_ARGV + ["--out", str(out)]) == 0
    return out


def test_tune_on_3d_diverts_writes_a_3d_divert_file_with_its_report(tuned_divert):
    from tuning.kinds import scenario_kind
    raw = json.loads(tuned_divert.read_text())
    gf = read_gains_file(str(tuned_divert))
    assert raw["dims"] == 3 and isinstance(gf["gains"], je.Gains3D)
    assert gf["gains"] != je.default_gains_3d("feedback")            # the steps moved them
    cfg = TuneConfig.from_dict(raw["config"])
    assert cfg.kind.name == "divert3d" and cfg.divert_ranges3d == DIVERT_RANGES
    assert raw["scenario"] == {"kind": "divert", "ranges": DIVERT_RANGES.to_dict()}
    opts = raw["options"]
    assert opts["track"] == "position" and set(opts["lateral_gains"]) == {"k_y", "kd_y", "ki_y"}
    assert len(raw["loss_history"]) == 3
    ev = raw["evaluation"]
    n_held = len(scenario_kind("divert3d").heldout(DIVERT_RANGES).tf)
    assert n_held == 324
    for name in ("start", "tuned"):
        assert ev[name]["train"]["n"] == 2 and ev[name]["heldout"]["n"] == n_held
        for s in ("train", "heldout"):
            r = ev[name][s]
            assert r["diverged"] == 0 and r["landed"] == r["n"], (name, s)
            for k in ("max_ez", "rms_ez", "max_ehor", "max_ex", "max_ey", "max_etheta",
                      "max_epsi", "max_landing_miss_y", "max_touchdown_speed"):
                assert np.isfinite(r[k]) and r[k] > 0, (name, s, k)
    w = ev["worst_heldout"]
    assert set(w) == {"z0", "tf", "x1", "y1", "t_div", "phi0", "pitch0"} and w["tf"] == 4.0
    assert set(raw["margins"]["tuned"]["hover"]) == {"height", "roll", "pitch", "yaw"}
    for name in ("d3_worst.png", "d3_learned.png"):
        png = tuned_divert.with_name(name)
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 50_000
    # the network: the 3-D layer's, trained (its last layer moved off zero), and flown
    net = je.LearnedFeedforward.from_json(gf["options"]["learned"])
    assert net.features == "3d" and net.sizes == (34, 4, 4)
    assert np.any(np.asarray(net.layers[-1].weight) != 0)


def test_evaluate_3d_divert_scenarios_agrees_with_simulate(tuned_divert, tmp_path, capsys):
    """evaluate --scenarios (header z0,tf,x1,y1,t_div) on the tuned file: each row's max|e_z|
    and horizontal error are `simulate`'s on the same DivertLanding3D with the file's gains
    and options; the first row, the report's worst held-out divert, is the report's maximum."""
    from tuning.evaluate import main as ev_main
    raw = json.loads(tuned_divert.read_text())
    w = raw["evaluation"]["worst_heldout"]
    csv = tmp_path / "s.csv"
    csv.write_text("z0,tf,x1,y1,t_div\n" + ",".join(repr(w[k]) for k in (
        "z0", "tf", "x1", "y1", "t_div")) + "\n-10,4,3,-4,0\n")
    js = tmp_path / "e.json"
    assert ev_main([str(tuned_divert), "--scenarios", str(csv), "--json", str(js)]) == 0
    assert "max horizontal" in capsys.readouterr().out
    cases = json.loads(js.read_text())["cases"]
    assert len(cases) == 2 and [c["x1"] for c in cases][1:] == [3.0]
    # the tiny run keeps every loop stable (lr 1e-3): an unstable one amplifies the float32
    # rounding of the batched path to 1e-4 (seen with lr 1e-2, pitch unstable)
    assert all(m["stable"] for m in raw["margins"]["tuned"]["hover"].values())
    gf = read_gains_file(str(tuned_divert))
    for c in cases:
        sc = je.DivertLanding3D(c["z0"], c["tf"], c["x1"], c["y1"], c["t_div"])
        r = je.simulate(sc, gf["gains"], je.paper_params(), mode=gf["mode"], **gf["options"])
        e = je.tracking_errors(r)
        assert c["max_ez"] == pytest.approx(float(e.max_ez), rel=1e-5)          # float32
        assert c["max_ehor"] == pytest.approx(float(e.max_ehor), rel=1e-5)
        assert c["landed"] and not c["diverged"]
    held = raw["evaluation"]["tuned"]["heldout"]
    assert cases[0]["max_ehor"] == pytest.approx(held["max_ehor"], rel=1e-5)


def test_resume_of_a_3d_divert_run(tuned_divert, tmp_path, capsys):
    """--resume with the same flags is fine, a different divert range is refused naming it,
    and an interrupted run resumed ends bit for bit where the fixture's run ended."""
    from tuning.loop import tune
    from tuning.tune import main
    raw = json.loads(tuned_divert.read_text())
    same = DIVERT_ARGV + ["--out", str(tuned_divert), "--resume", "--no-report"]
    assert main(same) == 0
    for flag, new, stored in (("--distance", ["0", "5"], "(0.0, 6.0)"),
                              ("--z0", ["-11", "-6"], "(-12.0, -6.0)")):
        argv = [a for a in same]
        i = argv.index(flag)
        argv[i + 1:i + 3] = new
        capsys.readouterr()
        assert main(argv) == 2
        assert f"{flag} ({float(new[0])}, {float(new[1])}) (stored: {stored})" in \
            capsys.readouterr().err
    cfg = TuneConfig.from_dict(raw["config"])
    part = str(tmp_path / "part.json")
    tune(cfg, part, progress=False, stop_after=1)
    resumed = tune(cfg, part, progress=False, resume=True)
    assert resumed["gains"] == raw["gains"] and resumed["loss_history"] == raw["loss_history"]


@pytest.mark.parametrize("argv, match", [
    (["--scenario", "divert", "--distance", "0", "5"],
     "--distance sets the 3-D divert target's distance range: it needs --dims 3 --scenario divert"),
    (["--dims", "3", "--bearing", "0", "1"], "--bearing sets the 3-D divert target's"),
    (["--dims", "3", "--scenario", "divert", "--y1", "-5", "5"],
     "--y1 is the planar divert target range"),
    (["--dims", "3", "--scenario", "divert", "--track", "position", "--inversion", "coupled",
      "--adapt", "disturbance"], "--adapt is not available with --dims 3"),
    (["--dims", "3", "--robust", "mean", "--spread", "identified"],
     "--spread identified (its covariance holds planar constants only) is not available"),
    (["--dims", "3", "--scenario", "divert", "--reference", "desired"],
     "they need --reference spacecraft"),
])
def test_tune_refuses_what_3d_diverts_lack(tmp_path, capsys, argv, match):
    from tuning.tune import main
    out = tmp_path / "g.json"
    base = ["--mode", "feedback", "--reference", "spacecraft"]
    assert main(base + argv + ["--out", str(out), "--no-progress"]) == 2
    assert match in capsys.readouterr().err and not out.exists()
