import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

import jaxemu as je
from jaxemu.montecarlo import ScenarioDist, mars_dist, monte_carlo
from jaxemu.cli.montecarlo import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHORT = ScenarioDist(z0=(-40.0, -15.0), tf=(3.0, 4.0))     # 400-step scenarios: fast tests
G = je.default_gains("feedback")
# the chunk of the float32 SHORT runs below (and of the 1-vs-4-devices script): one compiled
# chunk program serves them all (a chunk's results do not depend on its size: tested first)
CHUNK = 12


def test_same_seed_same_summary_and_chunk_does_not_matter():
    a = monte_carlo(jax.random.PRNGKey(7), 40, G, dist=SHORT, chunk=40)
    b = monte_carlo(jax.random.PRNGKey(7), 40, G, dist=SHORT, chunk=40)
    c = monte_carlo(jax.random.PRNGKey(7), 40, G, dist=SHORT, chunk=CHUNK)  # 4, padded
    assert a.summary == b.summary
    for k in a.metrics:
        np.testing.assert_array_equal(a.metrics[k], c.metrics[k], err_msg=k)
    for k in a.inputs:
        np.testing.assert_array_equal(a.inputs[k], c.inputs[k], err_msg=k)
    d = monte_carlo(jax.random.PRNGKey(8), 40, G, dist=SHORT)
    assert d.summary != a.summary
    # two "hosts" sharing the stream: scenarios 24..39 equal the tail of the single run
    e = monte_carlo(jax.random.PRNGKey(7), 16, G, dist=SHORT, first=24, chunk=CHUNK)
    for k in a.metrics:
        np.testing.assert_array_equal(e.metrics[k], a.metrics[k][24:], err_msg=k)


def test_zero_spread_reproduces_simulate(x64):
    zero = SHORT.replace(c_atm=0.0, m_h=0.0, z_w=0.0, k12=0.0, k13=0.0, act_a0=0.0, gust_w=0.0,
                         gust_v=0.0)
    r = monte_carlo(jax.random.PRNGKey(1), 6, G, dist=zero)
    p = je.paper_params()
    for k in je.montecarlo.UNCERTAIN:
        np.testing.assert_array_equal(r.inputs[k], getattr(p, k))
    for i in range(6):
        tr = je.landing_trajectory(r.inputs["z0"][i], r.inputs["phi0"][i], r.inputs["tf"][i])
        ro = je.simulate(tr, G, p, mode="feedback", n_steps=r.info["steps"])
        e = je.tracking_errors(ro)
        # equal to the last bits: the metrics are accumulated in the scan instead of reduced
        # afterwards, and XLA fuses the thrust differently (seen: 3e-15 relative)
        for k in ("max_ez", "max_ephi", "max_guidance", "max_ey"):
            assert r.metrics[k][i] == pytest.approx(float(getattr(e, k)), rel=1e-12), k
        assert r.metrics["rms_ez"][i] == pytest.approx(float(e.rms_ez), rel=1e-12)
        assert r.metrics["rms_ey"][i] == pytest.approx(float(e.rms_ey), rel=1e-12)
        assert not r.metrics["diverged"][i]
        assert r.metrics["min_thrust"][i] == pytest.approx(
            float(np.min(np.minimum(ro.f1, ro.f2)[ro.valid[1:]])), rel=1e-12)


def test_a_measured_trim_reaches_every_drawn_plant(x64):
    # m_h drawn alone (no gusts): with trim="measured" each scenario flies as `simulate` of the
    # same landing on its drawn plant with the option, and unlike the run without it
    only_m = SHORT.replace(c_atm=0.0, z_w=0.0, k12=0.0, k13=0.0, act_a0=0.0, gust_w=0.0,
                           gust_v=0.0)
    kw = dict(mode="feedback", reference="spacecraft", inversion="coupled")
    r = monte_carlo(jax.random.PRNGKey(4), 2, G, dist=only_m, trim="measured", **kw)
    assert r.info["trim"] == "measured"
    p = je.paper_params()
    for i in range(2):
        tr = je.landing_trajectory(r.inputs["z0"][i], r.inputs["phi0"][i], r.inputs["tf"][i])
        plant = p.replace(m_h=float(r.inputs["m_h"][i]))
        fly = lambda trim: je.tracking_errors(je.simulate(
            tr, G, plant, model=p, n_steps=r.info["steps"], trim=trim, **kw)).max_ez
        assert r.metrics["max_ez"][i] == pytest.approx(float(fly("measured")), rel=1e-12)
        assert abs(r.metrics["max_ez"][i] - float(fly("model"))) > 1e-4


def test_uncertainty_and_gusts_change_the_error():
    nominal = SHORT.replace(c_atm=0.0, m_h=0.0, z_w=0.0, k12=0.0, k13=0.0, act_a0=0.0,
                            gust_w=0.0, gust_v=0.0)
    a = monte_carlo(jax.random.PRNGKey(2), 64, G, dist=nominal, chunk=CHUNK)
    b = monte_carlo(jax.random.PRNGKey(2), 64, G, dist=SHORT.replace(gust_w=1.0, noise_h=0.01),
                    chunk=CHUNK)
    assert b.summary["max_ez"]["p90"] > a.summary["max_ez"]["p90"]
    m = b.inputs["m_h"]
    assert m.min() >= 15 * 0.9 - 1e-5 and m.max() <= 15 * 1.1 + 1e-5 and m.std() > 0.3


def test_drift_draws_within_its_ranges_and_changes_the_error():
    from jaxemu import DriftRanges
    a = monte_carlo(jax.random.PRNGKey(2), 32, G, dist=SHORT, chunk=CHUNK)
    b = monte_carlo(jax.random.PRNGKey(2), 32, G, dist=SHORT, drift=DriftRanges(0.05, 0.05),
                    chunk=CHUNK)
    c, s = b.inputs["c_atm_drift"], b.inputs["thrust_sag"]
    assert np.all(np.abs(c) <= 0.05) and np.all((s >= 0) & (s <= 0.05)) and c.std() > 0.01
    assert b.info["drift"] == {"c_atm": 0.05, "sag": 0.05} and a.info["drift"] is None
    np.testing.assert_array_equal(a.inputs["z0"], b.inputs["z0"])   # same scenarios
    assert not np.allclose(a.metrics["max_ez"], b.metrics["max_ez"])


def test_summary_equals_numpy_over_a_plain_re_simulation(x64):
    """The summary (mean, std, p50/p90/p99, max of each metric; the counts) equals NumPy's over
    the metrics of a plain `jaxemu.simulate` of each scenario with the same draws: the
    trajectory and the plant constants from the returned inputs, the emulator on the nominal
    model (no gusts: the draws are then all a scenario has)."""
    import dataclasses
    dist = SHORT.replace(gust_w=0.0, gust_v=0.0)
    n = 6
    r = monte_carlo(jax.random.PRNGKey(3), n, G, dist=dist)
    p = je.paper_params()
    assert np.all((r.inputs["tf"] >= 3.0) & (r.inputs["tf"] <= 4.0))
    assert np.all(6 * np.abs(r.inputs["z0"]) / r.inputs["tf"] ** 2 <= 12 + 1e-9)
    names = ("max_ez", "rms_ez", "max_ephi", "rms_ephi", "max_guidance", "saturated_fraction")
    per = {k: [] for k in names}
    for i in range(n):
        plant = dataclasses.replace(p, **{u: float(r.inputs[u][i])
                                          for u in je.montecarlo.UNCERTAIN})
        assert plant.m_h != p.m_h                       # the draw really perturbs the plant
        tr = je.landing_trajectory(r.inputs["z0"][i], r.inputs["phi0"][i], r.inputs["tf"][i])
        e = je.tracking_errors(je.simulate(tr, G, plant, mode="feedback", model=p,
                                           n_steps=r.info["steps"]))
        for k in names:
            per[k].append(float(getattr(e, k)))
    for k in names:
        v = np.array(per[k])
        expect = {"mean": v.mean(), "std": v.std(), "max": v.max(),
                  **{f"p{q}": np.percentile(v, q) for q in (50, 90, 99)}}
        for q, x in expect.items():
            assert r.summary[k][q] == pytest.approx(x, rel=1e-9, abs=1e-15), (k, q)
    m = np.array(per["max_ez"])
    assert r.summary["count"] == {"n": n, "diverged": 0, **{f"within_{w}m": int(np.sum(m <= w))
                                                            for w in (0.1, 1, 5)}}


_SCRIPT = """
import json, jax, jaxemu as je
from jaxemu.montecarlo import monte_carlo, ScenarioDist
r = monte_carlo(jax.random.PRNGKey(5), 24, je.default_gains("feedback"),
                dist=ScenarioDist(z0=(-40.0, -15.0), tf=(3.0, 4.0)), chunk=%d)
print(json.dumps({"devices": r.info["devices"], "m": {k: v.tolist() for k, v in r.metrics.items()}}))
""" % CHUNK


def test_one_and_four_host_devices_give_identical_results():
    outs = []
    for count in (1, 4):
        if count == 1 and jax.local_device_count() == 1:
            # this process has the one host device: the script's run, here (no interpreter
            # start; its chunk program is the tests' above)
            r = monte_carlo(jax.random.PRNGKey(5), 24, G, dist=SHORT, chunk=CHUNK)
            outs.append(json.loads(json.dumps({"devices": r.info["devices"], "m": {
                k: v.tolist() for k, v in r.metrics.items()}})))
            continue
        flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={count}"
        env = {**os.environ, "XLA_FLAGS": flags.strip(), "PYTHONPATH": ROOT}  # this run's own too
        r = subprocess.run([sys.executable, "-c", _SCRIPT], env=env, capture_output=True,
                           text=True, timeout=300, cwd=ROOT)
        assert r.returncode == 0, r.stderr[-2000:]
        outs.append(json.loads(r.stdout.strip().splitlines()[-1]))
    assert outs[0]["devices"] == 1 and outs[1]["devices"] == 4
    assert outs[0]["m"] == outs[1]["m"]


def test_mars_preset_runs():
    p = je.mars_params()
    d = mars_dist(z0=(-60.0, -30.0), tf=(25.0, 26.0))
    r = monte_carlo(jax.random.PRNGKey(0), 8, G, params=p, dist=d)
    assert r.info["steps"] == 2600 and r.summary["count"]["diverged"] == 0
    assert np.all(r.metrics["min_thrust"] >= 0.0)


@pytest.mark.parametrize("kw, match", [
    (dict(n=0), "n must be a positive"),
    (dict(n=10, chunk=0), "chunk must be a positive"),
    (dict(n=10, first=-1), "first must be a non-negative"),
    (dict(n=10, dist=ScenarioDist(m_h=-0.1)), "m_h must be a finite spread"),
    (dict(n=10, dist=ScenarioDist(m_h=1.0)), "non-positive m_h"),
    (dict(n=10, dist=ScenarioDist(z0=(-300.0, -200.0), tf=(2.0, 3.0))), "no feasible"),
    (dict(n=10, mode="fast"), "mode must be one of"),
    (dict(n=10, dt=True), "dt must be a positive"),
    (dict(n=10, inversion="cubic"), "inversion must be one of"),
    (dict(n=10, adapt="kalman"), "adapt must be one of"),
    (dict(n=10, adapt_gains={"omega_x": 1.0}), "adapt_gains: unknown"),
])
def test_bad_inputs_are_rejected(kw, match):
    with pytest.raises(ValueError, match=match):
        monte_carlo(jax.random.PRNGKey(0), gains=G, **kw)


def test_cli_writes_json_and_png(tmp_path, capsys):
    out, png = tmp_path / "mc.json", tmp_path / "mc.png"
    assert main(["--n", "16", "--json", str(out), "--plot", str(png), "--chunk", "8"]) == 0
    assert ("max_ey: lateral distance helicopter - spacecraft, not emulated with track "
            "'attitude'") in capsys.readouterr().out      # the default track: a footnote
    d = json.load(open(out))
    assert set(d["summary"]["max_ez"]) == {"mean", "std", "p50", "p90", "p99", "max"}
    assert len(d["worst"]) == 10 and d["info"]["devices"] >= 1
    assert d["info"]["trajectory_steps_per_second"] > 0
    assert png.stat().st_size > 20_000


@pytest.mark.parametrize("argv", [["--n", "0"], ["--n", "5", "--chunk", "-1"],
                                  ["--n", "5", "--gains", "/nonexistent.json"],
                                  ["--n", "5", "--preset", "venus"], [],
                                  ["--n", "5", "--drift-sag", "0.1"],
                                  ["--n", "5", "--drift", "--drift-c-atm", "1.5"],
                                  ["--n", "5", "--adapt", "kalman"]])
def test_cli_bad_arguments_exit_2_and_write_nothing(tmp_path, argv):
    out = tmp_path / "mc.json"
    try:
        rc = main(argv + ["--json", str(out)])
    except SystemExit as e:
        rc = e.code
    assert rc == 2 and not out.exists()


def test_cli_rejects_an_incomplete_gains_file(tmp_path):
    g = tmp_path / "g.json"
    g.write_text('{"mode": "feedback", "gains": {"k_coll": 0.1}}')
    assert main(["--n", "4", "--gains", str(g)]) == 2
