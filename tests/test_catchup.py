"""The collective catch-up (jaxemu.emulation.catchup, docs/model.md section 16.3), planar and
3-D: after N steps the actuator is on the state the inversion assumes (closed form of the
inversion, solve_ivp of the actuator), the start error it removes, and its refusals."""
import numpy as np
import pytest

import jaxemu as je

Z0, PHI0, TF = -100.0, 0.2, 10.0


def _collref(n, mode="feedback", dims=2, **kw):
    if dims == 3:
        tr, g = je.landing_trajectory_3d(Z0, PHI0, -PHI0, TF), je.default_gains_3d(mode)
    else:
        tr, g = je.landing_trajectory(Z0, PHI0, TF), je.default_gains(mode)
    r = je.simulate(tr, g, je.paper_params(), mode=mode, catch_up=n, **kw)
    return np.asarray(r.delta_collref, float), r


def _exact_least_norm(m0, n, p, dt=0.01):
    """The least-norm n-step sticks that zero the mismatch m0 on the exact zero-order-hold map
    of the actuator (scipy's expm, NumPy's pinv): an independent peer of the RK4-based ones."""
    from scipy.linalg import expm
    A = np.array([[0.0, 1.0], [-p.act_a0, -p.act_a1]])
    E = expm(np.block([[A, np.array([[0.0], [p.act_b0]])], [np.zeros((1, 3))]]) * dt)
    M, g = E[:2, :2], E[:2, 2]
    G = np.stack([np.linalg.matrix_power(M, n - 1 - j) @ g for j in range(n)], axis=1)
    return np.linalg.pinv(G) @ (-np.linalg.matrix_power(M, n) @ m0)


@pytest.mark.optimizing_compiler       # exact zeros between two programs (conftest.py)
@pytest.mark.parametrize("dims, n, saturate", [(2, 1, True), (2, 2, True), (2, 5, True),
                                               (2, 12, True), (3, 5, True), (2, 2, False)])
def test_after_the_horizon_the_actuator_is_on_the_state_the_inversion_assumes(x64, dims, n,
                                                                              saturate):
    """The corrections (the reference with the catch-up minus without: the desired-trajectory
    reference does not see the helicopter) drive the actuator mismatch m0 = (theta_hover -
    theta_req(0), -theta_req'(0)) to zero at the end of their horizon m: theta_req from the
    linear inversion of the cubic written out here, the actuator integrated by solve_ivp with
    the sticks held. Measured residual 2.3-4.3e-7 rad / 3.5-4.3e-6 rad/s (the corrections are
    computed on the RK4 step, the reference here is the exact flow) where no catch-up leaves
    0.018-0.050 rad / 0.17-0.32 rad/s. The horizon: n without saturation; with it, the shortest
    of n .. 2n whose sticks keep the collective within its limits (2n if none), decided here
    from the exact map's least-norm sticks (never one step, which cannot zero both: n = 1 flies
    2): on this landing (6 m/s^2 at the start) n = 2 needs all of 2n = 4 and still leaves the
    limits, n = 5 takes 7 steps, n = 12 its own 12. In 3-D
    (docs/model.md section 14) the linear collective inversion and the height cubic are the
    planar ones: the same closed form holds."""
    from scipy.integrate import solve_ivp
    p = je.paper_params()
    with_c, _ = _collref(n, dims=dims, saturate=saturate)
    without, _ = _collref(0, dims=dims, saturate=saturate)
    c = with_c - without
    zf = 0.0
    a2, a3 = 3 * (zf - Z0) / TF**2, -2 * (zf - Z0) / TF**3     # z(t) = z0 + a2 t^2 + a3 t^3
    z_theta = p.k_nl * p.c_atm**3 / (3 * p.m_h)
    d2h, d3h = -2 * a2, -6 * a3                                # h = -z, at t = 0 (dh = 0)
    th0 = p.theta_hover + d2h / z_theta
    dth0 = (d3h - p.z_w * d2h) / z_theta
    m = np.array([p.theta_hover - th0, -dth0])
    fits = lambda k: np.all((without[0] + _exact_least_norm(m, k, p) >= p.coll_min)
                            & (without[0] + _exact_least_norm(m, k, p) <= p.coll_max))
    horizon = (n if not saturate else
               next((k for k in range(max(n, 2), 2 * n) if fits(k)), 2 * n))
    assert horizon == {(1, True): 2, (2, True): 4, (5, True): 7, (12, True): 12,
                       (2, False): 2}[n, saturate]
    assert np.all(c[horizon:] == 0.0) and np.all(np.abs(c[:horizon]) > 0)
    np.testing.assert_allclose(c[:horizon], _exact_least_norm(m, horizon, p), rtol=0,
                               atol=5e-5 * np.max(np.abs(c)))   # RK4 vs exact: 1.1e-5
    m_free = m.copy()
    rhs = lambda t, x, u: [x[1], -p.act_a1 * x[1] - p.act_a0 * x[0] + p.act_b0 * u]
    for k in range(horizon):
        m = solve_ivp(rhs, (0, 0.01), m, args=(c[k],), rtol=1e-12, atol=1e-14).y[:, -1]
        m_free = solve_ivp(rhs, (0, 0.01), m_free, args=(0.0,), rtol=1e-12, atol=1e-14).y[:, -1]
    assert abs(m[0]) <= 1e-6 and abs(m[1]) <= 1e-5, m
    assert abs(m_free[0]) > 1e-2 and abs(m_free[1]) > 0.1, m_free


@pytest.mark.parametrize("dims", [2, 3])
def test_it_removes_most_of_the_start_error_of_the_steepest_landing(x64, dims):
    """The steepest default landing (6|z0|/tf^2 = 11.7 m/s^2), default feedback gains on the
    spacecraft reference, float64: max|e_z| 0.0356 m without, 0.0039 m with 5 steps, the roll
    untouched (planar); in 3-D (pitch0 0.1 rad) 0.0351 -> 0.0039 m, and the yaw error the
    collective's torque reaction caused with it 0.0032 -> 0.0004 rad."""
    g, p = je.default_gains("feedback"), je.paper_params()
    kw = dict(mode="feedback", reference="spacecraft", inversion="coupled")
    if dims == 3:
        tr, g = je.landing_trajectory_3d(-165.0, -0.105, 0.1, 9.2), je.default_gains_3d("feedback")
    else:
        tr = je.landing_trajectory(-165.0, -0.105, 9.2)
    e0 = je.tracking_errors(je.simulate(tr, g, p, **kw))
    e5 = je.tracking_errors(je.simulate(tr, g, p, catch_up=5, **kw))
    assert float(e5.max_ez) < 0.15 * float(e0.max_ez), (float(e5.max_ez), float(e0.max_ez))
    if dims == 2:
        assert float(e5.max_ephi) == pytest.approx(float(e0.max_ephi), rel=1e-3)
    else:
        assert float(e5.max_epsi) < 0.25 * float(e0.max_epsi), (e5.max_epsi, e0.max_epsi)


@pytest.mark.parametrize("kw, match", [
    ({"catch_up": -1}, r"catch_up must be an int of steps in \[0, 100\]"),
    ({"catch_up": True}, r"catch_up must be an int"),
    ({"catch_up": 2.0}, r"catch_up must be an int"),
    ({"catch_up": 101}, r"catch_up must be an int"),
])
def test_bad_values_are_refused_before_compiling(kw, match):
    with pytest.raises(ValueError, match=match):
        je.simulate(je.landing_trajectory(Z0, PHI0, TF), je.default_gains("feedback"),
                    je.paper_params(), mode="feedback", **kw)


@pytest.mark.parametrize("dims", [2, 3])
def test_with_position_tracking_it_catches_the_divert_start_up(x64, dims):
    """track="position" (docs/model.md sections 11, 14.3): the catch-up works on the position
    inversion's theta_ref. A divert from rest (z0 -40 m, tf 8 s, t_div 1 s), default feedback
    gains: max|e_z| 0.066 m without, 0.020 m with 5 steps (at t = 0.3 s both: the start lag),
    planar and 3-D; the corrections (the reference with minus without: the position
    inversion does not see the helicopter) stop within 2N steps (here after 6)."""
    p = je.paper_params()
    kw = dict(mode="feedback", reference="spacecraft", inversion="coupled", track="position")
    if dims == 3:
        sc, g = je.DivertLanding3D(z0=-40.0, tf=8.0, x1=3.0, y1=-2.0, t_div=1.0), \
            je.default_gains_3d("feedback")
    else:
        sc, g = je.DivertLanding(z0=-40.0, tf=8.0, y1=3.0, t_div=1.0), je.default_gains("feedback")
    r0, r5 = (je.simulate(sc, g, p, catch_up=n, **kw) for n in (0, 5))
    e0, e5 = (float(je.tracking_errors(r).max_ez) for r in (r0, r5))
    assert int(r0.status) == int(r5.status) == 0
    assert e5 < 0.5 * e0, (e5, e0)
    c = np.asarray(r5.delta_collref, float) - np.asarray(r0.delta_collref, float)
    # after the horizon only the last bits of two compiled programs differ (5.6e-17 measured)
    assert np.max(np.abs(c[10:])) <= 1e-15 and np.min(np.abs(c[:5])) > 1e-4


def test_a_gains_file_records_it(tmp_path):
    from jaxemu.io.gainsfile import load_gains_file, write_gains_file
    path = str(tmp_path / "g.json")
    write_gains_file(path, "feedback", je.default_gains("feedback"),
                     {"reference": "spacecraft", "catch_up": 5})
    assert load_gains_file(path)["options"]["catch_up"] == 5


@pytest.mark.parametrize("dims", [2, 3])
def test_monte_carlo_flies_it_as_simulate_does(x64, dims):
    """`monte_carlo(..., catch_up=5)` passes it to every scenario: each one's max|e_z| equals
    `simulate`'s of the same landing with catch_up=5 (no spreads, no gusts), and differs from
    the run without it. (tf 9.2 s and the coupled inversion, as in
    `test_it_removes_most_of_the_start_error_of_the_steepest_landing`: the two `simulate`
    programs here are that test's, compiled once.)"""
    from jaxemu.montecarlo import UNCERTAIN, UNCERTAIN_3D, ScenarioDist, ScenarioDist3D
    import jax
    nominal = {u: 0.0 for u in UNCERTAIN + (UNCERTAIN_3D if dims == 3 else ())}
    dist = (ScenarioDist3D if dims == 3 else ScenarioDist)(z0=(-40.0, -15.0), tf=(9.2, 9.2),
                                                           gust_w=0.0, gust_v=0.0, **nominal)
    g = je.default_gains_3d("feedback") if dims == 3 else je.default_gains("feedback")
    p, kw = je.paper_params(), dict(mode="feedback", reference="spacecraft",
                                    inversion="coupled", catch_up=5)
    r = je.monte_carlo(jax.random.PRNGKey(3), 2, g, dist=dist, **kw)
    assert r.info["catch_up"] == 5
    for i in range(2):
        inp = {k: float(r.inputs[k][i]) for k in ("z0", "phi0", "tf")}
        tr = (je.landing_trajectory_3d(inp["z0"], inp["phi0"], float(r.inputs["pitch0"][i]),
                                       inp["tf"]) if dims == 3
              else je.landing_trajectory(inp["z0"], inp["phi0"], inp["tf"]))
        fly = lambda n: float(je.tracking_errors(je.simulate(
            tr, g, p, n_steps=r.info["steps"], **{**kw, "catch_up": n})).max_ez)
        assert float(r.metrics["max_ez"][i]) == pytest.approx(fly(5), rel=1e-12)
        # (the run without: one `simulate` program where a second Monte-Carlo one was)
        assert abs(float(r.metrics["max_ez"][i]) - fly(0)) > 1e-4
