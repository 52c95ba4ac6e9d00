"""Divert landings (docs/model.md section 11): the guidance lands, the retarget is causal, position
emulation meets its targets, recorded thrusts and sticks replay through a NumPy
implementation of the plants, gradients, the evaluation files."""
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from benchmarks.peers import _f_helicopter, _f_spacecraft, _rk4
from jaxemu.scenarios.divert import DivertRanges, divert_grid, landing_report

G = je.default_gains("feedback")
POS = dict(mode="feedback", reference="spacecraft", inversion="coupled", track="position")


def _grid():
    """tf x z0 x t_div x y1 over the default ranges: the fastest, the lowest, the earliest
    and latest announcement, the largest |y1| of each."""
    return divert_grid(DivertRanges(), shape=(3, 3, 3, 4))


def _final(r, ld):
    n = np.round(np.asarray(ld.tf) / 0.01).astype(int)
    return je.SpacecraftState(*(np.asarray(a)[np.arange(len(n)), n] for a in r.spacecraft))


def test_guidance_lands_and_position_emulation_meets_its_targets(params):
    ld = _grid()
    assert ld.shape == (108,)
    r = je.simulate(ld, G, params, **POS)
    rep = landing_report(_final(r, ld), ld)
    assert bool(np.all(rep.landed)), np.asarray(rep.miss_y)[~np.asarray(rep.landed)]
    e = je.tracking_errors(r)
    assert not bool(np.any(r.diverged))
    assert float(np.max(e.max_ez)) <= 0.05 and float(np.max(e.max_ey)) <= 0.5
    # the helicopter really rolls its own way: the roll mismatch is large
    assert float(np.max(e.max_ephi)) > 0.1
    # attitude tracking on the same landings loses the lateral position
    ra = je.tracking_errors(je.simulate(ld, G, params, mode="feedback", reference="spacecraft",
                                        inversion="coupled"))
    assert float(np.max(ra.max_ey)) > 20 * float(np.max(e.max_ey))


def test_the_retarget_changes_nothing_before_t_div(x64, params):
    a = je.simulate(je.divert_landing(-80.0, 16.0, 30.0, 6.0), G, params, **POS)
    b = je.simulate(je.divert_landing(-80.0, 16.0, -20.0, 6.0), G, params, **POS)
    k = 600                                   # t_600 = 6.0 s = t_div: the first new command
    for f in ("y_s", "z_s", "phi_s", "y_h", "z_h", "f1", "delta_roll"):
        np.testing.assert_array_equal(getattr(a, f)[:k], getattr(b, f)[:k], err_msg=f)
    assert float(a.f1[k]) != float(b.f1[k]) and float(a.y_s[k + 1]) != float(b.y_s[k + 1])
    assert float(a.y_s[k]) == float(b.y_s[k])


def test_recorded_thrusts_and_sticks_replay_through_numpy_plants(x64, params):
    """A NumPy RK4 of both plants (benchmarks.peers, written apart from jaxemu), driven by
    the rollout's recorded thrusts and sticks, reproduces its states, lateral included."""
    ld = je.divert_landing(np.array([-100.0, -40.0]), np.array([20.0, 12.0]),
                           np.array([45.0, -10.0]), np.array([7.0, 0.0]), np.array([0.1, 0.0]))
    r = je.simulate(ld, G, params, **POS)
    for i in range(2):
        n = int(round(float(ld.tf[i]) / 0.01))
        xs = np.array([-float(ld.z0[i]), 0, float(ld.phi0[i]), 0, 0, 0])[:, None]
        xh = np.array([-float(ld.z0[i]), 0, float(ld.phi0[i]), 0, float(params.theta_hover), 0,
                       0, 0])[:, None]
        hist = [(xs, xh)]
        for k in range(n):
            u = lambda a: np.array([float(a[i, k])])
            xs = _rk4(_f_spacecraft, xs, u(r.f1), u(r.f2), params, 0.01)
            xh = _rk4(_f_helicopter, xh, u(r.delta_coll), u(r.delta_roll), params, 0.01)
            hist.append((xs, xh))
        got = {"z_s": [-s[0, 0] for s, _ in hist], "y_s": [s[4, 0] for s, _ in hist],
               "phi_s": [s[2, 0] for s, _ in hist], "z_h": [-h[0, 0] for _, h in hist],
               "y_h": [h[6, 0] for _, h in hist], "phi_h": [h[2, 0] for _, h in hist]}
        for k, v in got.items():
            np.testing.assert_allclose(np.asarray(getattr(r, k))[i, :n + 1], v, rtol=0,
                                       atol=1e-9, err_msg=k)


def test_position_weight_zero_is_attitude_tracking(x64, params):
    ld = je.divert_landing(-60.0, 14.0, 20.0, 4.0)
    att = je.simulate(ld, G, params, mode="feedback", reference="spacecraft",
                      inversion="coupled")
    w0 = je.simulate(ld, G, params, **POS, track_weight=0.0)
    np.testing.assert_allclose(w0.z_h, att.z_h, rtol=0, atol=1e-9)
    np.testing.assert_allclose(w0.phi_h, att.phi_h, rtol=0, atol=1e-11)


def test_gradients_of_a_divert_loss_match_central_differences(x64, params):
    ld = je.divert_landing(-20.0, 5.0, 4.0, 1.0)
    lat = je.LateralGains(2.0, 3.0, 0.5)

    def loss(g, lg):
        e = je.streaming_errors(ld, g, params, **POS, lateral_gains=lg)
        return e.mse_ez + e.mse_ey
    f = jax.jit(loss)
    gg, gl = jax.grad(loss, argnums=(0, 1))(G, lat)
    for name in ("k_coll", "kd_coll", "k_roll", "kd_roll", "ki_roll"):
        h = 1e-6 * abs(getattr(G, name))
        fd = (f(G._replace(**{name: getattr(G, name) + h}), lat)
              - f(G._replace(**{name: getattr(G, name) - h}), lat)) / (2 * h)
        assert float(getattr(gg, name)) == pytest.approx(float(fd), rel=1e-4), name
    for name in lat._fields:
        h = 1e-6 * abs(getattr(lat, name))
        fd = (f(G, lat._replace(**{name: getattr(lat, name) + h}))
              - f(G, lat._replace(**{name: getattr(lat, name) - h}))) / (2 * h)
        assert float(getattr(gl, name)) == pytest.approx(float(fd), rel=1e-4), name


def test_feasibility_rule_and_bad_scenarios(params):
    assert bool(je.divert_feasible(-100.0, 20.0, 50.0, 8.0))
    assert not bool(je.divert_feasible(-150.0, 10.0, 0.0, 0.0))         # 9 > 0.8 g_s
    for kw, match in ((dict(z0=-400.0, tf=10.0, y1=0.0, t_div=0.0), "6\\|z0\\|/tf"),
                      (dict(z0=-50.0, tf=10.0, y1=0.0, t_div=7.0), "tf - t_div"),
                      (dict(z0=-50.0, tf=10.0, y1=60.0, t_div=0.0), "6\\|y1\\|"),
                      (dict(z0=-50.0, tf=10.0, y1=0.0, t_div=-1.0), "t_div"),
                      (dict(z0=50.0, tf=10.0, y1=0.0, t_div=0.0), "z0 must be < 0")):
        with pytest.raises(ValueError, match=match):
            je.divert_landing(**kw)
    with pytest.raises(ValueError, match='reference="spacecraft"'):
        je.simulate(je.divert_landing(-50.0, 10.0, 0.0, 0.0), G, params, mode="feedback")
    with pytest.raises(ValueError, match="needs mode"):
        je.simulate(je.divert_landing(-50.0, 10.0, 0.0, 0.0), je.default_gains("paper"), params,
                    mode="paper", reference="spacecraft", inversion="coupled", track="position")


def _gains(tmp_path):
    from jaxemu.io.gainsfile import write_gains_file
    p = str(tmp_path / "g.json")
    write_gains_file(p, "feedback", G, {k: v for k, v in POS.items() if k != "mode"})
    return p


def test_evaluate_writes_cases_and_rollouts_that_replay(tmp_path):
    from tuning.evaluate import NPZ_KEYS, main
    csv = tmp_path / "s.csv"
    csv.write_text("z0,tf,y1,t_div,phi0\n-60,14,20,4,0.0\n-30,10,-5,2,0.1\n")
    out, npz = tmp_path / "e.json", tmp_path / "r.npz"
    assert main([_gains(tmp_path), "--scenarios", str(csv), "--json", str(out),
                 "--save-rollouts", str(npz)]) == 0
    cases = json.load(open(out))["cases"]
    assert [c["y1"] for c in cases] == [20.0, -5.0]
    for c in cases:
        assert {"max_ey", "landing_miss_y", "touchdown_speed", "landed"} <= set(c)
        assert c["landed"] is True and c["landing_miss_y"] <= 0.5
    z = np.load(npz)
    assert set(z.files) == set(NPZ_KEYS)
    assert z["z_s"].shape == (2, 1401) and z["f1"].shape == (2, 1400)
    assert np.isnan(z["z_s"][1, 1001:]).all() and np.isfinite(z["z_s"][1, :1001]).all()
    assert np.isnan(z["f1"][1, 1000:]).all() and np.isfinite(z["f1"][1, :1000]).all()
    np.testing.assert_allclose(z["t"][0, :3], [0.0, 0.01, 0.02])
    # the arrays are the rollouts' (of the same batch: near touchdown the guidance's gain is
    # high, and vectorised and scalar code differ in the last bits, which it amplifies)
    p = je.paper_params()
    with jax.enable_x64(False):
        ld = je.divert_landing(np.array([-60.0, -30.0]), np.array([14.0, 10.0]),
                               np.array([20.0, -5.0]), np.array([4.0, 2.0]), np.array([0.0, 0.1]))
        r = je.simulate(ld, G, p, **POS)
        # float32 runs compiled apart: equal to float32 rounding, which the 4th-order Lie
        # derivatives of the position inversion raise to ~3e-4 rad of roll stick
        np.testing.assert_allclose(z["y_h"][1, :1001], r.y_h[1, :1001], rtol=0, atol=1e-3)
        np.testing.assert_allclose(z["delta_roll"][1, :1000], r.delta_roll[1, :1000], rtol=0,
                                   atol=2e-3)
    # --save-rollouts also with today's --cases files
    cases_csv = tmp_path / "c.csv"
    cases_csv.write_text("z0,phi0,tf\n-40,0.2,5\n")
    from jaxemu.io.gainsfile import write_gains_file
    today = str(tmp_path / "today.json")          # today's landings with today's options
    write_gains_file(today, "feedback", G, {})
    assert main([today, "--cases", str(cases_csv), "--save-rollouts",
                 str(tmp_path / "c.npz")]) == 0
    assert np.load(tmp_path / "c.npz")["z_h"].shape == (1, 501)


@pytest.mark.parametrize("content, row", [
    ("z0,tf,y1,t_div\n-60,14,20,4\n-400,10,0,0\n", "row 2"),            # infeasible
    ("z0,tf,y1,t_div\n-60,14,20,14\n", "row 1: t_div"),                  # t_div >= tf
    ("z0,tf,y1,t_div\n-60,14,20,4\n-60,nan,0,1\n", "row 2: non-finite"),
    ("z0,tf,t_div\n-60,14,4\n", "missing \\['y1'\\]"),
    ("z0,tf,y1,t_div\n-60,14,x,4\n", "row 1: non-numeric"),
])
def test_evaluate_refuses_a_bad_row_and_writes_nothing(tmp_path, capsys, content, row):
    from tuning.evaluate import main
    csv = tmp_path / "s.csv"
    csv.write_text(content)
    out, npz = tmp_path / "e.json", tmp_path / "r.npz"
    assert main([_gains(tmp_path), "--scenarios", str(csv), "--json", str(out),
                 "--save-rollouts", str(npz)]) == 2
    import re
    assert re.search(row, capsys.readouterr().err)
    assert not out.exists() and not npz.exists()


def test_tune_and_monte_carlo_on_diverts(tmp_path):
    from jaxemu.cli.montecarlo import main as mc_main
    from tuning.tune import main as tune_main
    out = str(tmp_path / "d.json")
    assert tune_main(["--mode", "feedback", "--reference", "spacecraft", "--track", "position",
                      "--scenario", "divert", "--steps", "2", "--batch", "2", "--z0", "-20",
                      "-10", "--tf", "6", "6", "--out", out, "--no-progress",
                      "--no-report"]) == 0
    gf = json.load(open(out))
    assert gf["options"]["track"] == "position" and set(gf["options"]["lateral_gains"]) == {
        "k_y", "kd_y", "ki_y"}
    assert gf["scenario"]["kind"] == "divert" and "track" not in gf["scenario"]
    assert set(gf["gains"]) == set(je.Gains._fields)
    js = tmp_path / "mc.json"
    assert mc_main(["--n", "8", "--scenario", "divert", "--gains", out, "--json", str(js)]) == 0
    d = json.load(open(js))
    assert "landing_miss_y" in d["summary"] and d["summary"]["count"]["landed"] <= 8
    assert "y1" in d["worst"][0] and "t_div" in d["worst"][0]
