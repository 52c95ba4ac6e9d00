"""Divert landings (docs/model.md section 11): the guidance lands on the envelope's edges, the
retarget is causal, with no divert it flies the rest-to-rest cubic, position emulation meets its
targets and its inversion equals the derivatives of an independently integrated motion,
recorded thrusts and sticks replay through a NumPy implementation of the plants, gradients,
the position-emulation envelope's one check, the evaluation files."""
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from benchmarks.peers import _f_helicopter, _f_spacecraft, _rk4
from jaxemu.scenarios.divert import (V_ENV, DivertRanges, check_diverts, divert_from_unit,
                                     divert_grid, divert_refusal, landing_report,
                                     within_envelope)

G = je.default_gains("feedback")
POS = dict(mode="feedback", reference="spacecraft", inversion="coupled", track="position")


def _grid():
    """tf x z0 x t_div x y1 over the default ranges, the grid's nodes from edge to edge:
    tf = 10, 20, 30 s; z0 from the feasible part's lowest (peak descent 8 m/s where the
    envelope binds) to -30 m; t_div = 0, (tf - 4)/2 and tf - 4 (4 s left); y1 at both ends
    (the lateral rule's limit where it binds, else +-60 m) and a third of the way in."""
    return divert_grid(DivertRanges(), shape=(3, 3, 3, 4), edges=True)


def test_the_grid_holds_the_envelopes_edges():
    ld = _grid()
    z0, tf, y1, t_div = (np.asarray(getattr(ld, k), float) for k in ("z0", "tf", "y1", "t_div"))
    left = tf - t_div
    assert tf.min() == 10.0 and tf.max() == 30.0 and t_div.min() == 0.0
    assert left.min() == pytest.approx(4.0, abs=1e-5)
    lateral = 6 * np.abs(y1) / left**2
    assert lateral.max() == pytest.approx(3.0, rel=1e-5)              # |y1| at the rule's limit
    assert np.sum(np.isclose(lateral, 3.0, rtol=1e-5)) == 30          # where tf - t_div <= 10.95 s
    peak = 1.5 * np.abs(z0) / tf
    assert peak.max() == pytest.approx(V_ENV, rel=1e-6)               # peak descent at v_env
    assert np.sum(np.isclose(peak, V_ENV, rtol=1e-6)) == 24           # at tf = 10 and 20 s
    assert np.all(within_envelope(z0, tf)) and np.all(je.divert_feasible(z0, tf, y1, t_div))
    check_diverts(ld)                                                  # every one may be flown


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
    # default gains: max|e_z| 0.0566 m at tf = 10 s with the peak descent at v_env (the
    # guidance asks for 3.2 m/s^2 down from rest at once, the collective actuator lags), 0.042 m
    # on the held-out cell centres (docs/divert.md); max|e_y| 0.21 m
    assert float(np.max(e.max_ez)) <= 0.06 and float(np.max(e.max_ey)) <= 0.5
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


def test_zem_zev_without_a_divert_flies_the_rest_to_rest_cubic(x64, params):
    """y1 = 0 (the target never moves) and phi0 = 0: the law's lateral demand is zero, and its
    vertical one, 6 ZEM/t_go^2 - 2 ZEV/t_go from rest to rest, is the feedback form of the
    cubic of docs/model.md section 4 (Eq. 1), h(t) = |z0| (1 - 3 s^2 + 2 s^3), s = t/tf
    (written out here).
    The law is sampled (its thrust held over each 0.01 s step), which departs from the cubic at
    first order in dt: max|h_s - h| 0.0304 / 0.0152 / 0.0076 m at dt = 0.02 / 0.01 / 0.005 s
    (measured), at mid-descent; within 0.02 m here, and touchdown within 2 mm."""
    z0, tf = -80.0, 16.0
    r = je.simulate(je.divert_landing(z0, tf, 0.0, 0.0), G, params, **POS)
    t = np.asarray(r.t)
    s = t / tf
    h = -z0 * (1 - 3 * s**2 + 2 * s**3)
    err = np.abs(-np.asarray(r.z_s) - h)
    assert err.max() <= 0.02 and err[-1] <= 0.002
    assert 4.0 <= t[np.argmax(err)] <= 12.0                  # not a start or end effect
    assert np.max(np.abs(np.asarray(r.y_s))) <= 1e-12
    assert np.max(np.abs(np.asarray(r.phi_s))) <= 1e-12


def test_position_inversion_equals_derivatives_of_the_integrated_motion(x64, params):
    """track="position": the reference sticks of the loop (delta_collref, delta_rollref at step
    k) equal the helicopter's planar thrust-vector inversion (docs/divert.md) written out on the
    derivatives of h_s and y_s up to the 4th, taken from a degree-13 polynomial fit of the
    spacecraft's continuous closed-loop motion from the rollout's state at t_k: `solve_ivp`
    (DOP853, rtol 1e-13) of the NumPy spacecraft (benchmarks.peers) under the built-in guidance,
    its roll command moving at the rate of its own update. At t_k = 6.2 s, 0.2 s after a 50 m
    divert, the command is rate-limited (1 rad/s) over the whole +-0.1 s fit window, so the
    motion is smooth there. Measured: collective rel 2.5e-10, roll rel 6e-9 (holding the
    guidance's state over the step instead, `closed_loop_field` without dt, moves them by 1.8e-4
    and 3e-2)."""
    from scipy.integrate import solve_ivp
    from jaxemu.control.guidance import DivertGuidance, GuidanceState
    p = params
    ld = je.divert_landing(-80.0, 16.0, 50.0, 6.0)
    r = je.simulate(ld, G, p, **POS)
    k0 = 620
    t0 = k0 * 0.01
    gd = DivertGuidance(ld, dt=0.01)
    X = [np.asarray(a) for a in r.spacecraft]
    xs = lambda k: je.SpacecraftState(*(jnp.asarray(a[k]) for a in X))
    cmd = jax.jit(lambda st, t, x: gd.commands(st, t, x, p))
    st = gd.init(xs(0), p)
    for k in range(k0):                          # the guidance's state at step k0, as in the loop
        st = cmd(st, k * 0.01, xs(k))[0]
    assert bool(st.diverted) and float(st.target_y) == 50.0
    step = jax.jit(lambda phi_cmd, t, x: gd.step(GuidanceState(phi_cmd, st.target_y,
                                                               st.diverted), t, x, p))

    def rhs(t, v):
        new, (f1, f2) = step(jnp.asarray(v[6]), t, je.SpacecraftState(*map(jnp.asarray, v[:6])))
        f1, f2 = (float(np.clip(f, p.f_min, p.f_max)) for f in (f1, f2))
        return np.append(_f_spacecraft(v[:6], f1, f2, p), (float(new.phi_cmd) - v[6]) / 0.01)

    v0 = np.array([a[k0] for a in X] + [float(st.phi_cmd)])
    back, fwd = (solve_ivp(rhs, (t0, t0 + d * 0.1), v0, method="DOP853", rtol=1e-13,
                           atol=1e-13, dense_output=True) for d in (-1, 1))
    tau = np.linspace(t0 - 0.1, t0 + 0.1, 101)
    V = np.where(tau < t0, back.sol(np.minimum(tau, t0)), fwd.sol(np.maximum(tau, t0)))
    rates = np.array([rhs(u, V[:, i])[6] for i, u in enumerate(tau)])
    np.testing.assert_allclose(rates, 1.0, rtol=0, atol=1e-9)        # rate-limited throughout
    dh, dy = ([float(np.polynomial.Polynomial.fit(tau - t0, V[i], 13).deriv(j)(0.0))
               for j in range(5)] for i in (0, 4))
    # T_h = d2h + g_h - z_w dh, T_y = d2y - y_v dy and their first two derivatives
    a = [dh[j + 2] - p.z_w * dh[j + 1] + (p.g_h if j == 0 else 0.0) for j in range(3)]
    b = [dy[j + 2] - p.y_v * dy[j + 1] for j in range(3)]
    r2 = a[0] ** 2 + b[0] ** 2
    phi = np.arctan2(b[0], a[0])                            # phi_pos, clipped at 1 rad: 0.21 here
    assert abs(phi) < 0.5
    num = a[0] * b[1] - b[0] * a[1]
    dphi = num / r2
    d2phi = (a[0] * b[2] - b[0] * a[2]) / r2 - num * 2 * (a[0] * a[1] + b[0] * b[1]) / r2**2
    # theta = K T_h sec(phi) + 1.5/c (Eq. 7 solved, Gamma = m_h T_h / cos phi)
    K, sec, tn = 3 * p.m_h / (p.k_nl * p.c_atm**3), 1 / np.cos(phi), np.tan(phi)
    th = K * a[0] * sec + 1.5 / p.c_atm
    dth = K * (a[1] * sec + a[0] * sec * tn * dphi)
    d2th = K * (a[2] * sec + 2 * a[1] * sec * tn * dphi
                + a[0] * (sec * tn**2 + sec**3) * dphi**2 + a[0] * sec * tn * d2phi)
    coll = (d2th + p.act_a1 * dth + p.act_a0 * th) / p.act_b0
    roll = (d2phi + p.k13 * dphi) / p.k12
    assert float(r.delta_collref[k0]) == pytest.approx(coll, rel=1e-8)
    assert float(r.delta_rollref[k0]) == pytest.approx(roll, rel=1e-7)


def test_recorded_thrusts_and_sticks_replay_through_numpy_plants(x64, params):
    """A NumPy RK4 of both plants (benchmarks.peers, written apart from jaxemu), driven by
    the rollout's recorded thrusts and sticks, reproduces its states, lateral included."""
    ld = je.divert_landing(np.array([-100.0, -40.0]), np.array([20.0, 12.0]),
                           np.array([45.0, -10.0]), np.array([7.0, 0.0]), np.array([0.1, 0.0]))
    r = je.simulate(ld, G, params, **POS)
    rec = {k: np.asarray(getattr(r, k)) for k in ("f1", "f2", "delta_coll", "delta_roll")}
    for i in range(2):
        n = int(round(float(ld.tf[i]) / 0.01))
        xs = np.array([-float(ld.z0[i]), 0, float(ld.phi0[i]), 0, 0, 0])[:, None]
        xh = np.array([-float(ld.z0[i]), 0, float(ld.phi0[i]), 0, float(params.theta_hover), 0,
                       0, 0])[:, None]
        hist = [(xs, xh)]
        for k in range(n):
            u = lambda a: np.array([float(a[i, k])])
            xs = _rk4(_f_spacecraft, xs, u(rec["f1"]), u(rec["f2"]), params, 0.01)
            xh = _rk4(_f_helicopter, xh, u(rec["delta_coll"]), u(rec["delta_roll"]), params, 0.01)
            hist.append((xs, xh))
        got = {"z_s": [-s[0, 0] for s, _ in hist], "y_s": [s[4, 0] for s, _ in hist],
               "phi_s": [s[2, 0] for s, _ in hist], "z_h": [-h[0, 0] for _, h in hist],
               "y_h": [h[6, 0] for _, h in hist], "phi_h": [h[2, 0] for _, h in hist]}
        for k, v in got.items():
            np.testing.assert_allclose(np.asarray(getattr(r, k))[i, :n + 1], v, rtol=0,
                                       atol=1e-9, err_msg=k)


def test_position_weight_zero_is_attitude_tracking(x64, params):
    ld = je.divert_landing(-80.0, 16.0, 20.0, 4.0)      # 1600 steps: the program of the tests above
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
    # one program gives the gradient and the loss values the central differences take
    vg = jax.jit(jax.value_and_grad(loss, argnums=(0, 1)))
    f = lambda g, lg: vg(g, lg)[0]
    gg, gl = vg(G, lat)[1]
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


def test_one_check_refuses_beyond_the_position_emulation_envelope():
    """docs/model.md section 11: peak descent 1.5|z0|/tf at most v_env = 8 m/s, in the one check
    (`divert_refusal`) that the scenario file, the ranges and `check_diverts` share."""
    assert V_ENV == 8.0
    edge = -V_ENV * 10.0 / 1.5                                           # 8 m/s exactly
    assert divert_refusal(edge, 10.0, 0.0, 0.0) is None
    assert bool(within_envelope(np.float32(edge), np.float32(10.0)))      # float32 rounding
    for z0, tf, peak in ((-53.5, 10.0, "8.03"), (-110.0, 11.0, "15"), (-190.0, 16.0, "17.8")):
        assert je.divert_feasible(z0, tf, 0.0, 0.0)                      # feasible, yet refused
        assert not within_envelope(z0, tf)
        assert divert_refusal(z0, tf, 0.0, 0.0) == (
            f"beyond the position-emulation envelope: peak descent 1.5|z0|/tf = {peak} m/s > "
            "v_env = 8 m/s (docs/model.md section 11)")
    assert divert_refusal(-400.0, 10.0, 0.0, 0.0).startswith("infeasible: 6|z0|/tf^2 = 24")
    assert divert_refusal(10.0, 10.0, 0.0, 0.0).startswith("z0 = 10 m must be < 0")
    ok = je.divert_landing(np.array([-40.0, -110.0]), np.array([10.0, 11.0]), 0.0, 0.0)
    with pytest.raises(ValueError, match="scenario 2 .*z0 -110, tf 11.*beyond the position"):
        check_diverts(ok)
    check_diverts(je.divert_landing(-40.0, 10.0, 5.0, 1.0))


@pytest.mark.parametrize("kw, match", [
    (dict(max_descent=8.5), "max_descent must lie in \\(0, v_env = 8\\]"),
    (dict(max_descent=0.0), "max_descent must lie in"),
    (dict(z0=(-150.0, -100.0), tf=(10.0, 12.0)),
     "no scenario at tf = 10 s may be flown .*beyond the position-emulation envelope: peak "
     "descent 1.5\\|z0\\|/tf = 15 m/s"),
    (dict(z0=(-300.0, -200.0), tf=(10.0, 12.0)), "tf = 10 s may be flown .*infeasible: 6\\|z0"),
    (dict(y1=(20.0, 60.0)), "y1 = 20 m, t_div = 6 s\\): infeasible: 6\\|y1\\|"),
    (dict(max_descent=5.0, z0=(-100.0, -60.0), tf=(10.0, 30.0)), "peak descent 1.5\\|z0\\|/tf = 9 "
     "m/s > v_env = 5 m/s"),
])
def test_divert_ranges_beyond_the_envelope_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        DivertRanges(**kw)


def test_divert_ranges_check_with_another_plants_gravity():
    r = DivertRanges(z0=(-150.0, -50.0))
    assert r.check() is r
    with pytest.raises(ValueError, match="infeasible: 6\\|z0\\|/tf\\^2 = 3 > 0.8 g_s = 2.97"):
        r.check(3.711)                                         # the mars preset's g_s


def test_the_sampler_draws_inside_the_envelope_and_reaches_its_edge():
    assert DivertRanges().max_descent == V_ENV
    r = DivertRanges(z0=(-150.0, -30.0), tf=(10.0, 14.0))             # the envelope binds
    ld = je.sample_diverts(jax.random.PRNGKey(0), np.arange(512), r)
    z0, tf, y1, t_div = (np.asarray(getattr(ld, k), float) for k in ("z0", "tf", "y1", "t_div"))
    assert np.all(within_envelope(z0, tf)) and np.all(je.divert_feasible(z0, tf, y1, t_div))
    assert np.all((z0 >= -150.0) & (z0 <= -30.0)) and (1.5 * np.abs(z0) / tf).max() > 7.9
    u = np.array([[0.0, 0.0, 1.0, 1.0, 0.5], [1.0, 0.0, 0.0, 0.0, 0.5]])
    e = divert_from_unit(jnp.asarray(u), r)
    assert np.asarray(1.5 * np.abs(e.z0) / e.tf) == pytest.approx([V_ENV, V_ENV], rel=1e-6)
    check_diverts(e)


def _gains(tmp_path):
    from jaxemu.io.gainsfile import write_gains_file
    p = str(tmp_path / "g.json")
    write_gains_file(p, "feedback", G, {k: v for k, v in POS.items() if k != "mode"})
    return p


def test_evaluate_writes_cases_and_rollouts_that_replay(tmp_path, capsys):
    from tuning.evaluate import NPZ_KEYS, main
    csv = tmp_path / "s.csv"
    csv.write_text("z0,tf,y1,t_div,phi0\n-60,14,20,4,0.0\n-30,10,-5,2,0.1\n")
    out, npz = tmp_path / "e.json", tmp_path / "r.npz"
    assert main([_gains(tmp_path), "--scenarios", str(csv), "--json", str(out),
                 "--save-rollouts", str(npz)]) == 0
    assert "not emulated" not in capsys.readouterr().out     # track position: e_y is emulated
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
    ("z0,tf,y1,t_div\n-60,14,20,4\n-400,10,0,0\n", "row 2: infeasible"),
    ("z0,tf,y1,t_div\n-60,14,20,4\n-110,11,0,0\n",                    # feasible, 15 m/s
     "row 2: beyond the position-emulation envelope: peak descent 1.5\\|z0\\|/tf = 15 m/s"),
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


def test_tune_monte_carlo_and_tradeoff_on_diverts(tmp_path, capsys):
    """One tuning run on diverts (its compile is the suite's costliest) serves Monte-Carlo,
    tuning.tradeoff and evaluate."""
    from jaxemu.cli.montecarlo import main as mc_main
    from tuning import batches, evaluate
    from tuning.tradeoff import main as tradeoff_main
    from tuning.tune import main as tune_main
    out = str(tmp_path / "d.json")
    assert tune_main(["--mode", "feedback", "--reference", "spacecraft", "--track", "position",
                      "--scenario", "divert", "--steps", "2", "--batch", "2", "--z0", "-20",
                      "-10", "--tf", "6", "6", "--out", out, "--no-progress",
                      "--no-report", "--scales", "fixed"]) == 0
    gf = json.load(open(out))
    assert gf["options"]["track"] == "position" and set(gf["options"]["lateral_gains"]) == {
        "k_y", "kd_y", "ki_y"}
    assert gf["scenario"]["kind"] == "divert" and "track" not in gf["scenario"]
    assert set(gf["gains"]) == set(je.Gains._fields)
    js = tmp_path / "mc.json"
    capsys.readouterr()
    assert mc_main(["--n", "8", "--scenario", "divert", "--gains", out, "--json", str(js)]) == 0
    assert "not emulated" not in capsys.readouterr().out       # track position: no footnote
    d = json.load(open(js))
    # the spacecraft lands on all 8: its closed loop (guidance and spacecraft plant) is
    # untouched by the Monte-Carlo's spreads and gusts (all on the helicopter), and the guidance
    # lands on every scenario of the ranges' edge-to-edge grid (the first test here)
    assert "landing_miss_y" in d["summary"] and d["summary"]["count"]["landed"] == 8
    assert d["summary"]["count"]["n"] == 8 and d["summary"]["count"]["diverged"] == 0
    assert d["summary"]["landing_miss_y"]["max"] <= 0.5
    assert "y1" in d["worst"][0] and "t_div" in d["worst"][0]
    g = out
    js, png = tmp_path / "t.json", tmp_path / "t.png"
    capsys.readouterr()
    assert tradeoff_main([g, "--weights", "0", "1", "--json", str(js), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    n = len(batches.heldout_diverts(je.DivertRanges(z0=(-20.0, -10.0), tf=(6.0, 6.0))).tf)
    assert f"{n} held-out divert landings" in text and f"wrote {js}" in text
    assert f"wrote {png}" in text
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    t = json.load(open(js))
    assert t["gains_file"] == g and t["weights"] == [0.0, 1.0] and t["diverged"] == [0, 0]
    assert {len(t[k]) for k in ("max_ey", "max_ephi", "max_ez")} == {2}
    # weight 1 is the file's own system: evaluate on the same held-out diverts agrees
    ev = tmp_path / "e.json"
    assert evaluate.main([g, "--json", str(ev)]) == 0
    s = json.load(open(ev))["summary"]
    assert s["n"] == n and s["diverged"] == 0
    for k in ("max_ey", "max_ephi", "max_ez"):
        assert t[k][1] == pytest.approx(s[k], rel=1e-5), k
    # 0 = attitude: the lateral error grows, the roll mismatch shrinks (5.4 m vs 0.04 m,
    # 0.0027 vs 0.13 rad on this file)
    assert t["max_ey"][0] > 10 * t["max_ey"][1]
    assert t["max_ephi"][0] < t["max_ephi"][1] / 10
