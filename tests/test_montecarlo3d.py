"""Monte-Carlo of 3-D landings (docs/model.md section 14, docs/3d.md "Monte-Carlo in 3-D"):
the wiring against `jaxemu.simulate`, planar draws unchanged by the 3-D sub-stream, the 3-D
extras' ranges and effect, chunk-size independence, the refusals, and the command line on a
3-D gains file (with a campaign).

Kept short: 400-step scenarios (tf 3 .. 4 s) and one float32 chunk size (CHUNK) shared by the
tests, so that one compiled 3-D chunk program serves most of them."""
import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from conftest import run_main
from jaxemu.cli.montecarlo import main
from jaxemu.montecarlo import (METRICS_3D, UNCERTAIN, UNCERTAIN_3D, ScenarioDist,
                               ScenarioDist3D, monte_carlo, sample_scenarios)
from jaxemu.montecarlo import runner as runner2d
from jaxemu.montecarlo import runner3d
from jaxemu.montecarlo import campaign as C

SHORT = ScenarioDist(z0=(-40.0, -15.0), tf=(3.0, 4.0))
SHORT3 = ScenarioDist3D(z0=(-40.0, -15.0), tf=(3.0, 4.0))
G = je.default_gains("feedback")
G3 = je.default_gains_3d("feedback")
CHUNK = 8
NOMINAL3 = SHORT3.replace(**{u: 0.0 for u in UNCERTAIN + UNCERTAIN_3D})

# Scenarios 0..7 of PRNGKey(11) on SHORT, planar, chunk 8, float32, computed by the planar
# runner before the 3-D code was added (this commit's parent): the draws, and max|e_z| to
# 1e-3 (loose enough for another CPU's float32 rounding, far tighter than a different draw).
GOLDEN_Z0 = [-21.621341705322266, -27.21250343322754, -23.230304718017578, -16.872873306274414,
             -15.629136085510254, -18.277700424194336, -16.661130905151367, -18.620956420898438]
GOLDEN_M_H = [16.17691421508789, 15.466498374938965, 15.162626266479492, 15.945096015930176,
              14.113832473754883, 15.003238677978516, 16.228870391845703, 13.609739303588867]
GOLDEN_MAX_EZ = [0.2957420349121094, 0.2520599365234375, 0.27918148040771484,
                 0.25113582611083984, 0.24720001220703125, 0.13320350646972656,
                 0.2670612335205078, 0.22371482849121094]


@pytest.fixture(scope="module")
def runs():
    """The float32 runs several tests read (one compiled 3-D program of CHUNK, one planar)."""
    key = jax.random.PRNGKey(11)
    return {"planar": monte_carlo(key, 8, G, dist=SHORT, chunk=CHUNK),
            "3d": monte_carlo(key, 16, G3, dist=SHORT3, chunk=CHUNK),
            "nominal": monte_carlo(key, 16, G3, dist=NOMINAL3, chunk=CHUNK),
            "spread": monte_carlo(key, 16, G3, dist=NOMINAL3.replace(k14=0.5, k16=0.5),
                                  chunk=CHUNK)}


def test_zero_and_drawn_spreads_reproduce_simulate(x64):
    """No gusts: each scenario equals `jaxemu.simulate` of the same `Trajectory3D`, with the
    nominal plant (zero spreads: the constants recorded are the nominal ones exactly) and with
    the plant built from the recorded constants and the emulator on the nominal model."""
    p = je.paper_params()
    for dist in (NOMINAL3.replace(gust_w=0.0, gust_v=0.0), SHORT3.replace(gust_w=0.0,
                                                                           gust_v=0.0)):
        r = monte_carlo(jax.random.PRNGKey(1), 4, G3, dist=dist)
        assert r.info["dims"] == 3 and r.info["steps"] == 400
        for i in range(4):
            plant = dataclasses.replace(p, **{u: float(r.inputs[u][i])
                                              for u in UNCERTAIN + UNCERTAIN_3D})
            if dist.k14 == 0.0:
                assert all(getattr(plant, u) == getattr(p, u) for u in UNCERTAIN + UNCERTAIN_3D)
            else:
                assert plant.k14 != p.k14 and plant.k_qz != p.k_qz     # really perturbed
            tr = je.landing_trajectory_3d(r.inputs["z0"][i], r.inputs["phi0"][i],
                                          r.inputs["pitch0"][i], r.inputs["tf"][i])
            e = je.tracking_errors(je.simulate(tr, G3, plant, mode="feedback", model=p,
                                               n_steps=r.info["steps"]))
            assert not r.metrics["diverged"][i]
            for k in METRICS_3D:
                assert r.metrics[k][i] == pytest.approx(float(getattr(e, k)), rel=1e-12,
                                                        abs=1e-15), (k, i)


def test_planar_draws_unchanged_and_shared_with_3d(runs):
    planar, three = runs["planar"], runs["3d"]
    np.testing.assert_allclose(planar.inputs["z0"], GOLDEN_Z0, rtol=1e-6)
    np.testing.assert_allclose(planar.inputs["m_h"], GOLDEN_M_H, rtol=1e-6)
    np.testing.assert_allclose(planar.metrics["max_ez"], GOLDEN_MAX_EZ, rtol=1e-3)
    assert "pitch0" not in planar.inputs and "max_etheta" not in planar.metrics
    assert "max_etheta" not in planar.summary and "max_ez" in planar.summary
    sc = jax.jit(sample_scenarios)(jax.random.PRNGKey(11), jnp.arange(8), SHORT)
    p = je.paper_params()
    for k in ("z0", "phi0", "tf", "dh0", "dphi0"):
        np.testing.assert_allclose(planar.inputs[k], getattr(sc, k), rtol=1e-6, err_msg=k)
    for j, u in enumerate(UNCERTAIN):
        np.testing.assert_allclose(planar.inputs[u], getattr(p, u) * np.asarray(sc.scale)[:, j],
                                   rtol=1e-6, err_msg=u)
    # the 3-D run of the same key flies the planar run's landings and planar plants
    for k in ("z0", "phi0", "tf", "dh0", "dphi0") + UNCERTAIN:
        np.testing.assert_array_equal(three.inputs[k][:8], planar.inputs[k], err_msg=k)


def test_3d_extras_in_their_ranges_vary_and_matter(runs):
    r, p = runs["3d"], je.paper_params()
    pitch0 = r.inputs["pitch0"]
    assert np.all((pitch0 >= SHORT3.pitch0[0]) & (pitch0 <= SHORT3.pitch0[1]))
    assert pitch0.std() > 0.2 and not np.allclose(pitch0, r.inputs["phi0"])
    for u in UNCERTAIN_3D:
        v, nom, s = r.inputs[u] / getattr(p, u), 1.0, getattr(SHORT3, u)
        assert np.all((v >= nom - s - 1e-6) & (v <= nom + s + 1e-6)), u
        assert v.std() > s / 4, u
    assert set(METRICS_3D) <= set(r.summary) and r.summary["count"]["diverged"] == 0
    nominal, spread = runs["nominal"], runs["spread"]
    np.testing.assert_array_equal(nominal.inputs["pitch0"], pitch0)   # same sub-stream
    for u in UNCERTAIN_3D:
        np.testing.assert_array_equal(nominal.inputs[u], np.float32(getattr(p, u)))
    assert spread.inputs["k14"].std() > 5.0 and spread.inputs["k15"].std() == 0.0
    # measured: p90 of max|e_theta| 2.0x, of max|e_psi| 1.09x (yaw's error is mostly the torque
    # reaction's, k_qz); z unchanged
    p90 = lambda r, k: r.summary[k]["p90"]
    assert p90(spread, "max_etheta") > 1.5 * p90(nominal, "max_etheta")
    assert p90(spread, "max_epsi") > 1.03 * p90(nominal, "max_epsi")


@pytest.mark.optimizing_compiler
def test_chunk_size_does_not_matter():
    """Bit for bit across chunk sizes: three programs of the same arithmetic, all compiled
    here (under the optimising compiler, conftest.py; unoptimised code differs in the last
    bits between them), `runs["3d"]` among them again."""
    a = monte_carlo(jax.random.PRNGKey(11), 16, G3, dist=SHORT3, chunk=CHUNK)
    b = monte_carlo(jax.random.PRNGKey(11), 16, G3, dist=SHORT3, chunk=16)
    c = monte_carlo(jax.random.PRNGKey(11), 8, G3, dist=SHORT3, first=4, chunk=CHUNK)
    assert a.info["chunk"] == CHUNK and b.info["chunk"] == 16
    for k in a.metrics:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k], err_msg=k)
        np.testing.assert_array_equal(a.metrics[k][4:12], c.metrics[k], err_msg=k)
    for k in a.inputs:
        np.testing.assert_array_equal(a.inputs[k], b.inputs[k], err_msg=k)
    assert a.summary == b.summary


def _identified():
    from jaxemu.scenarios.spread import IdentifiedSpread
    return IdentifiedSpread(np.array([15.0]), np.eye(1), ("m_h",))


@pytest.mark.parametrize("kw, match", [
    (dict(divert=je.DivertRanges(), reference="spacecraft", track="position",
          inversion="coupled"), r"3-D gains need divert=jaxemu.DivertRanges3D"),
    (dict(divert=je.DivertRanges3D(z0=(-20.0, -10.0), tf=(6.0, 6.0))),
     'divert landings need reference="spacecraft"'),
    (dict(gains=G, dist=SHORT, divert=je.DivertRanges3D(z0=(-20.0, -10.0), tf=(6.0, 6.0)),
          reference="spacecraft"), r"planar gains need divert=jaxemu.DivertRanges"),
    (dict(drift=je.DriftRanges()), "drift= .* is planar only"),
    (dict(spread="identified"), "spread= .* is planar only"),
    (dict(adapt="disturbance"), "adapt='disturbance' is not available in 3-D"),
    (dict(learned="planar"), r"a network for the planar layer .* given to a 3-D scenario"),
    (dict(dist=SHORT),
     r"3-D gains need dist=jaxemu.ScenarioDist3D .*ScenarioDist3D\.from_planar\(dist\)"),
    (dict(gains=G), "a ScenarioDist3D needs jaxemu.Gains3D"),
    (dict(controller=lambda t, x, p: (1.0, 1.0)), r"a 3-D controller returns \(F1, F2"),
    (dict(mode="paper", gains=je.default_gains_3d("paper"), track="position",
          reference="spacecraft", inversion="coupled"), 'track="position" .*mode="feedback"'),
    (dict(dist=dataclasses.replace(SHORT3, pitch0=(0.5, 0.1))), "dist.pitch0 range"),
    (dict(dist=dataclasses.replace(SHORT3, pitch0=(-2.0, 0.0))), r"inside \(-pi/2, pi/2\)"),
    (dict(dist=dataclasses.replace(SHORT3, k14=-0.1)), "dist.k14 must be a finite spread"),
    (dict(dist=dataclasses.replace(SHORT3, x_u=float("nan"))), "dist.x_u must be a finite"),
    (dict(dist=dataclasses.replace(SHORT3, k16=1.0)), "dist.k16 = 1.0 would allow"),
    (dict(dist=dataclasses.replace(SHORT3, m_h=1.5)), "non-positive m_h"),
    (dict(n=0), "n must be a positive"),
])
def test_refusals_before_compiling(kw, match, monkeypatch):
    def compiled(*a, **k):
        raise AssertionError("reached the chunk runner")
    monkeypatch.setattr(runner3d, "run_chunks", compiled)
    monkeypatch.setattr(runner2d, "run_chunks", compiled)
    kw = {"n": 8, "gains": G3, "dist": SHORT3, **kw}
    if kw.get("spread") == "identified":
        kw["spread"] = _identified()
    if kw.get("learned") == "planar":
        kw["learned"] = je.LearnedFeedforward.planar(je.paper_params())
    with pytest.raises(ValueError, match=match):
        monte_carlo(jax.random.PRNGKey(0), **kw)


def test_dist3d_replace_checks_and_lifts_a_planar_dist():
    with pytest.raises(ValueError, match="dist.k_qz must be a finite spread"):
        SHORT3.replace(k_qz=-1.0)
    d = ScenarioDist3D.from_planar(je.mars_dist(), k14=0.2)
    assert d.tf == (25.0, 40.0) and d.k14 == 0.2 and d.k16 == 0.10 and d.x_u == 0.20
    assert ScenarioDist3D.from_dict(d.to_dict()) == d
    leaves = jax.tree_util.tree_leaves(d)          # a pytree: every field a leaf
    assert len(leaves) == len(jax.tree_util.tree_leaves(ScenarioDist())) + 2 + 6


def _mc_here(argv, capsys):
    return run_main(main, argv, capsys)


@pytest.fixture(scope="module")
def gains3d_file(tmp_path_factory):
    from jaxemu.io.gainsfile import write_gains_file
    path = tmp_path_factory.mktemp("g3") / "fb3d.json"
    write_gains_file(str(path), "feedback", je.default_gains_3d("feedback"), {})
    return str(path)


def test_cli_lifts_the_presets_distribution_for_a_3d_file(gains3d_file):
    from jaxemu.cli.montecarlo import _inputs, parser
    inp = _inputs(parser().parse_args(["--n", "8", "--gains", gains3d_file]))
    assert inp["dist"] == ScenarioDist3D() and isinstance(inp["gains"], je.Gains3D)
    inp = _inputs(parser().parse_args(["--n", "8", "--gains", gains3d_file, "--preset", "mars"]))
    assert inp["dist"] == ScenarioDist3D.from_planar(je.mars_dist())
    assert type(_inputs(parser().parse_args(["--n", "8"]))["dist"]) is ScenarioDist


def test_cli_on_a_3d_gains_file_and_its_campaign(tmp_path, capsys, gains3d_file, runs,
                                                  monkeypatch):
    # the preset's distribution shortened to SHORT (lifted to SHORT3: the CLI's lifting of the
    # default is the test above), so that the fixture's compiled chunk program serves
    import jaxemu.cli.montecarlo as cli
    monkeypatch.setattr(cli, "ScenarioDist", lambda: SHORT)
    out = tmp_path / "mc3d.json"
    rc, printed, err = _mc_here(["--n", "8", "--seed", "3", "--gains", gains3d_file,
                                 "--json", str(out)], capsys)
    assert rc == 0, err[-2000:]
    d = json.load(open(out))
    assert d["dims"] == 3 and d["info"]["dims"] == 3 and d["info"]["steps"] == 400
    assert set(METRICS_3D) <= set(d["summary"]) and d["summary"]["count"]["n"] == 8
    assert {"pitch0", "k14", "k_qz", "max_ez"} <= set(d["worst"][0])
    assert set(d["gains"]) == set(je.Gains3D._fields) and d["dist"] == SHORT3.to_dict()
    assert "8 3-D scenarios" in printed and "max_etheta" in printed and "max_epsi" in printed
    ref = monte_carlo(jax.random.PRNGKey(3), 8, G3, dist=SHORT3)
    assert d["summary"] == json.loads(json.dumps(ref.summary))     # the API's run
    # the same run as a campaign (one chunk of 8: the same compiled program)
    camp = tmp_path / "camp"
    rc, printed, err = _mc_here(["--n", "8", "--seed", "3", "--gains", gains3d_file,
                                 "--campaign", str(camp), "--chunk", "8",
                                 "--json", str(tmp_path / "camp.json")], capsys)
    assert rc == 0, err[-2000:]
    assert json.load(open(tmp_path / "camp.json"))["summary"] == d["summary"]
    assert json.load(open(camp / C.MANIFEST))["config"]["dims"] == 3
    metrics, inputs = C.read_chunk(C.chunk_path(str(camp), 0), 0, 8)
    assert "max_etheta" in metrics and "pitch0" in inputs and "k17" in inputs


@pytest.mark.parametrize("flags, named", [
    (["--drift"], "--drift"),
    (["--spread", "identified"], "--spread identified"),
    (["--adapt", "disturbance"], "--adapt disturbance"),
])
def test_cli_refuses_planar_only_flags_on_a_3d_file(tmp_path, capsys, gains3d_file, flags,
                                                    named):
    out = tmp_path / "mc.json"
    rc, _, err = _mc_here(["--n", "8", "--gains", gains3d_file, "--json", str(out)] + flags,
                          capsys)
    assert rc == 2 and not out.exists()
    assert err.startswith(f"error: {named} is planar only") and err.count("\n") == 1


@pytest.mark.parametrize("option", [{"adapt": "disturbance"}, {"trim": "measured"}])
def test_cli_refuses_a_3d_file_with_a_planar_only_option(tmp_path, capsys, option):
    path = tmp_path / "g.json"
    with open(path, "w") as f:
        json.dump({"mode": "feedback", "dims": 3, "options": option,
                   "gains": dict(zip(je.Gains3D._fields, map(float, G3)))}, f)
    out = tmp_path / "mc.json"
    rc, _, err = _mc_here(["--n", "8", "--gains", str(path), "--json", str(out)], capsys)
    (name,) = option
    assert rc == 2 and f"option '{name}', planar only" in err and not out.exists()


# ------------------------------------------------------------------- 3-D divert landings

DIV3 = je.DivertRanges3D(z0=(-20.0, -10.0), tf=(6.0, 6.0), distance=(0.0, 8.0))
POS = dict(reference="spacecraft", track="position", inversion="coupled")


@pytest.fixture(scope="module")
def divert_run():
    """8 float32 3-D diverts of DIV3 with SHORT3's spreads and no gusts (one compiled chunk
    program, shared with the command line's test)."""
    return monte_carlo(jax.random.PRNGKey(3), 8, G3, dist=SHORT3.replace(gust_w=0.0,
                                                                          gust_v=0.0),
                       divert=DIV3, chunk=CHUNK, **POS)


def test_3d_divert_landings_fly_as_simulate_and_land_by_section_14(divert_run):
    """Each drawn divert (the documented sub-stream, feasible, inside DIV3) flies as
    `jaxemu.simulate` of that `DivertLanding3D` with the plant of the recorded constants says
    (the emulator on the nominal model), and its landing report is section 14's criteria
    recomputed in NumPy from that rollout's spacecraft at tf."""
    from jaxemu.montecarlo.chunks import DIVERT_STREAM
    from jaxemu.scenarios.divert3d import sample_diverts_3d
    r, p = divert_run, je.paper_params()
    assert r.info["scenario"] == "divert" and r.info["steps"] == 600
    d = sample_diverts_3d(jax.random.fold_in(jax.random.PRNGKey(3), DIVERT_STREAM),
                          jnp.arange(8), DIV3)
    for k in ("z0", "tf", "x1", "y1", "t_div"):        # (eager vs jitted cos/sin: last bits)
        np.testing.assert_allclose(r.inputs[k], getattr(d, k), rtol=1e-6, atol=1e-6,
                                   err_msg=k)
    dist = np.hypot(r.inputs["x1"], r.inputs["y1"])
    assert np.all(dist <= 8.0 + 1e-5) and np.ptp(dist) > 2.0 and np.ptp(r.inputs["t_div"]) > 0.3
    assert np.all(je.divert3d_feasible(r.inputs["z0"], r.inputs["tf"], r.inputs["x1"],
                                       r.inputs["y1"], r.inputs["t_div"]))
    assert r.summary["count"]["landed"] == 8 and r.summary["landing_miss"]["max"] <= 0.5
    for i in range(8):
        plant = dataclasses.replace(p, **{u: float(r.inputs[u][i])
                                          for u in UNCERTAIN + UNCERTAIN_3D})
        ld = je.divert_landing_3d(*(r.inputs[k][i] for k in ("z0", "tf", "x1", "y1", "t_div")))
        sim = je.simulate(ld, G3, plant, mode="feedback", model=p, n_steps=600, **POS)
        e = je.tracking_errors(sim)
        # float32, two programs (a vmapped chunk, a single rollout): the maxima to rounding;
        # the RMS to 5e-3, because at the step where tf - t reaches the guidance's floor
        # t_go_min (a kink of the ZEM/ZEV law) the spacecraft reference's derivatives take
        # either side's value with the rounding of t (one sample of the collective reference,
        # 0.006 rad; measured in float64: maxima equal, RMS 1e-3 apart, vmapped vs not)
        # (the horizontal errors, 1e-4 .. 6e-2 m, are differences of ~10 m float32 positions
        # over 600 closed-loop steps: measured up to 1.1e-5 m apart, so 5e-5 m absolute)
        for k in ("max_ez", "max_ex", "max_ey", "max_ehor", "max_ephi", "max_etheta",
                  "max_epsi"):
            tol = 5e-5 if k in ("max_ex", "max_ey", "max_ehor") else 1e-6
            assert r.metrics[k][i] == pytest.approx(float(getattr(e, k)), rel=1e-4,
                                                    abs=tol), (k, i)
        for k in ("rms_ez", "rms_ex", "rms_ey"):
            assert r.metrics[k][i] == pytest.approx(float(getattr(e, k)), rel=5e-3,
                                                    abs=5e-5), (k, i)
        x = {c: float(np.asarray(getattr(sim.spacecraft, c))[-1]) for c in ("x", "y", "z",
                                                                             "vx", "vy", "vz")}
        miss = np.hypot(x["x"] - r.inputs["x1"][i], x["y"] - r.inputs["y1"][i])
        speed = np.sqrt(x["vx"] ** 2 + x["vy"] ** 2 + x["vz"] ** 2)
        # (a float32 position of ~10 m is good to ~1e-6 m; the misses are ~2e-3 m)
        assert r.metrics["landing_miss"][i] == pytest.approx(miss, rel=1e-3, abs=1e-5)
        assert r.metrics["touchdown_speed"][i] == pytest.approx(speed, rel=1e-3, abs=1e-5)
        assert bool(r.metrics["landed"][i]) == (miss <= 0.5 and abs(x["z"]) <= 0.5
                                                and speed <= 0.5)


def test_cli_runs_3d_diverts_of_a_3d_position_file(tmp_path, capsys, divert_run, monkeypatch):
    from jaxemu.io.gainsfile import write_gains_file
    import jaxemu.cli.montecarlo as cli
    import jaxemu.scenarios.divert3d as d3
    monkeypatch.setattr(cli, "ScenarioDist", lambda: SHORT.replace(gust_w=0.0, gust_v=0.0))
    monkeypatch.setattr(d3, "DivertRanges3D", lambda: DIV3)     # the fixture's program
    g = tmp_path / "g3.json"
    write_gains_file(str(g), "feedback", G3, POS)
    out = tmp_path / "mc.json"
    rc, printed, err = _mc_here(["--n", "8", "--seed", "3", "--gains", str(g), "--scenario",
                                 "divert", "--chunk", "8", "--json", str(out)], capsys)
    assert rc == 0, err[-2000:]
    js = json.load(open(out))
    assert js["scenario"] == "divert" and js["dims"] == 3
    assert js["summary"] == json.loads(json.dumps(divert_run.summary))
    assert js["summary"]["count"]["landed"] == 8 and "landing_miss" in printed
    assert "landed 8" in printed and {"x1", "y1", "t_div", "max_ehor"} <= set(js["worst"][0])
    top = max(range(8), key=lambda i: divert_run.metrics["max_ehor"][i])
    assert js["worst"][0]["index"] == top                       # ranked by the horizontal error
