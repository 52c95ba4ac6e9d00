"""The 3-D tuning path (docs/3d.md): `TuneConfig(dims=3)`, the 3-D scenario kinds, the gains
file's "dims": 3, and the command lines on a 3-D file (tune, evaluate, margins): a tiny run
on short landings, its file replayed by `jaxemu.simulate`, evaluate's NPZ against the
rollouts it stores, and every dimension mismatch refused with a message."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import jaxemu as je
from jaxemu.io.gainsfile import GainsFileError, read_gains_file, write_gains_file
from jaxemu.scenarios.landing3d import Ranges3D
from tuning.config import TuneConfig
from tuning.kinds3d import read_cases_3d

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHORT = Ranges3D(z0=(-8.0, -4.0), phi0=(-0.3, 0.3), tf=(2.0, 3.0), pitch0=(-0.3, 0.3))


def _run(*args):
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    out = tmp_path_factory.mktemp("t3d") / "g3.json"
    r = _run("-m", "tuning.tune", "--dims", "3", "--mode", "feedback", "--steps", "2", "--batch", "3", "--z0", "-8", "-4", "--tf", "2", "3",
             "--phi0", "-0.3", "0.3", "--pitch0", "-0.3", "0.3", "--out", str(out),
             "--no-progress", "--checkpoint-every", "1", "--no-report")
    assert r.returncode == 0, r.stderr
    return out, r.stdout


def test_config_round_trip_and_refusals():
    cfg = TuneConfig(mode="feedback", dims=3, ranges3d=SHORT,
                     options={"reference": "spacecraft"})
    assert cfg.kind.name == "landing3d" and cfg.scenario_ranges == SHORT
    assert TuneConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert "dims" not in TuneConfig(mode="feedback").to_dict()     # planar files unchanged
    for kw, match in ((dict(robust="mean"), "--robust"), (dict(learned="mlp"), "--learned"),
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
    assert gf["dims"] == 3 and gf["mode"] == "feedback"
    assert gf["gains"] != je.default_gains_3d("feedback")           # the steps moved them
    cfg = TuneConfig.from_dict(json.loads(out.read_text())["config"])
    assert cfg.dims == 3 and cfg.ranges3d.pitch0 == (-0.3, 0.3)
    tr = je.landing_trajectory_3d(-6.0, 0.1, -0.2, 2.5)
    r = je.simulate(tr, gf["gains"], je.paper_params(), mode=gf["mode"], **gf["options"])
    assert int(r.status) == 0 and float(je.tracking_errors(r).max_ez) < 0.5   # 2 steps only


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
    mg = report.margins_summary(cfg, gf["gains"], 0.3)
    assert set(mg["hover"]) == {"height", "roll", "pitch", "yaw"}


def test_evaluate_a_3d_file_on_cases_with_json_and_npz(tuned, tmp_path):
    out, _ = tuned
    csv = tmp_path / "cases.csv"
    csv.write_text("z0,phi0,pitch0,tf\n-6,0.1,-0.2,2.5\n-5,-0.2,0.25,2.0\n")
    js, npz = tmp_path / "e.json", tmp_path / "r.npz"
    r = _run("-m", "tuning.evaluate", str(out), "--cases", str(csv), "--json", str(js),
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
    m = _run("-m", "jaxemu.margins", str(out))
    assert m.returncode == 0 and "pitch" in m.stdout and "yaw" in m.stdout, m.stderr


@pytest.mark.parametrize("header, which, match", [
    ("z0,phi0,tf\n-6,0.1,2.5\n", "3d", "z0,phi0,pitch0,tf"),
    ("z0,phi0,pitch0,tf\n-6,0.1,0.1,2.5\n", "planar", "3-D cases"),
    ("z0,phi0,pitch0,tf\n-3000,0.1,0.1,2\n", "3d", "row 1: infeasible"),
])
def test_evaluate_refuses_a_dimension_mismatch(tuned, tmp_path, header, which, match):
    out, _ = tuned
    if which == "planar":
        out = tmp_path / "g2.json"
        write_gains_file(str(out), "feedback", je.default_gains("feedback"), {})
    csv = tmp_path / "c.csv"
    csv.write_text(header)
    r = _run("-m", "tuning.evaluate", str(out), "--cases", str(csv), "--json",
             str(tmp_path / "x.json"))
    assert r.returncode == 2 and match in r.stderr and not (tmp_path / "x.json").exists()
