"""3-D divert landings (docs/model.md section 14, "Divert in 3-D"): the feasibility rule against
the formula written out, the grid's edges, the sampler, the evaluation file's errors, the
built-in 3-D guidance (the rest-to-rest cubic without a divert, mirror symmetry between the two
horizontal axes, the planar divert's lateral behaviour, the causal retarget), every feasible
divert of a grid with its edges lands, position tracking (`track="position"`) on held-out
diverts with the default gains, its inversion against derivatives of an independently
integrated motion, and the recorded inputs replayed through the independent plants of
`tests/_reference3d.py`."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from _reference3d import replay_3d, spacecraft3d_rhs, spec_params_3d
from jaxemu.control.guidance3d import DivertGuidance3D
from jaxemu.engine.scenario import scenario_type
from jaxemu.scenarios.divert3d import (DivertRanges3D, check_diverts_3d, divert3d_grid,
                                       divert3d_refusal, divert_landing_3d, read_scenarios_3d,
                                       sample_diverts_3d)

G = je.default_gains_3d("feedback")
POS = dict(mode="feedback", reference="spacecraft", inversion="coupled", track="position")
DT = 0.01


def _plain_feasible(z0, tf, x1, y1, t_div, g=9.81):
    left = tf - t_div
    return ((6 * np.abs(z0) / tf**2 <= 0.8 * g) & (t_div >= 0) & (left >= 4)
            & (6 * np.sqrt(x1**2 + y1**2) / np.maximum(left, 1e-9) ** 2 <= 3))


def test_feasibility_is_the_planar_rule_with_the_divert_distance():
    rng = np.random.default_rng(3)
    n = 4000
    z0, tf = rng.uniform(-300, -1, n), rng.uniform(4, 30, n)
    t_div = rng.uniform(-1, 26, n)
    x1, y1 = rng.uniform(-80, 80, n), rng.uniform(-80, 80, n)
    left = tf - t_div
    margin = np.minimum.reduce([np.abs(6 * np.abs(z0) / tf**2 - 0.8 * 9.81), np.abs(t_div),
                                np.abs(left - 4),
                                np.abs(6 * np.hypot(x1, y1) / np.maximum(left, 1e-9)**2 - 3)])
    keep = margin > 1e-4                                  # away from the rule's boundaries
    want = _plain_feasible(z0, tf, x1, y1, t_div)[keep]
    got = np.asarray(je.divert3d_feasible(z0, tf, x1, y1, t_div))[keep]
    np.testing.assert_array_equal(got, want)
    assert 0.1 < want.mean() < 0.9
    # with x1 = 0 it is the planar rule; a diagonal target is judged by its distance
    np.testing.assert_array_equal(np.asarray(je.divert3d_feasible(z0, tf, 0.0, y1, t_div)),
                                  np.asarray(je.divert_feasible(z0, tf, y1, t_div)))
    assert bool(je.divert_feasible(-50.0, 14.0, 40.0, 4.0))            # 6 * 40 / 100 = 2.4
    assert not bool(je.divert3d_feasible(-50.0, 14.0, 40.0, 40.0, 4.0))  # 6 * 56.6 / 100 = 3.4


def _edge_grid():
    """tf x z0 x t_div x distance x bearing over the default ranges, nodes edge to edge in the
    first four (tf 10, 20, 30 s; z0 from the feasible part's lowest, peak descent 8 m/s where
    the envelope binds, to -30 m; t_div 0, (tf - 4)/2, tf - 4; distance 0 and its largest, 60
    m or the lateral rule's limit), bearings -120, 0, 120 degrees."""
    return divert3d_grid(DivertRanges3D(), shape=(3, 3, 3, 2, 3), edges=True)


def test_the_grid_holds_the_envelopes_edges():
    ld = _edge_grid()
    z0, tf, x1, y1, t_div = (np.asarray(getattr(ld, k), float)
                             for k in ("z0", "tf", "x1", "y1", "t_div"))
    left = tf - t_div
    assert ld.shape == (162,) and tf.min() == 10.0 and tf.max() == 30.0 and t_div.min() == 0.0
    assert left.min() == pytest.approx(4.0, abs=1e-5)
    lateral = 6 * np.hypot(x1, y1) / left**2
    assert lateral.max() == pytest.approx(3.0, rel=1e-5)             # the lateral rule's limit
    peak = 1.5 * np.abs(z0) / tf
    assert peak.max() == pytest.approx(je.V_ENV, rel=1e-6)          # peak descent at v_env
    assert np.all(_plain_feasible(z0, tf, x1, y1, t_div) | (np.abs(lateral - 3) < 1e-5))
    assert (x1 > 1).any() and (x1 < -1).any() and (y1 > 1).any() and (y1 < -1).any()
    check_diverts_3d(ld)                                              # every one may be flown


def test_the_sampler_draws_feasible_diverts_inside_the_envelope_in_every_direction():
    r = DivertRanges3D(z0=(-150.0, -30.0), tf=(10.0, 14.0))           # the envelope binds
    ld = sample_diverts_3d(jax.random.PRNGKey(0), np.arange(512), r)
    z0, tf, x1, y1, t_div = (np.asarray(getattr(ld, k), float)
                             for k in ("z0", "tf", "x1", "y1", "t_div"))
    assert np.all(je.within_envelope(z0, tf)) and (1.5 * np.abs(z0) / tf).max() > 7.9
    assert np.all(je.divert3d_feasible(z0, tf, x1, y1, t_div))
    b = np.arctan2(y1, x1)
    assert np.histogram(b, bins=4, range=(-np.pi, np.pi))[0].min() > 90  # uniform direction
    check_diverts_3d(ld)


def _fly(ld, p):
    """The built-in guidance alone on the spacecraft (its own scan: RK4, inputs held)."""
    g = DivertGuidance3D(ld, dt=DT)
    x0 = je.spacecraft3d_at_rest(-ld.z0, ld.phi0, ld.pitch0, p)

    def body(c, k):
        x, s = c
        s, u = g.step(s, k * DT, x, p)
        return (je.spacecraft3d_advance(x, tuple(je.clip_thrust_3d(u, p)), p, DT), s), (x, u)
    (xf, _), (xs, u) = jax.lax.scan(body, (x0, g.init(x0, p)), jnp.arange(round(ld.tf / DT)))
    xs = jax.tree_util.tree_map(lambda a, b: np.append(np.asarray(a), np.asarray(b)), xs, xf)
    return xs, np.stack([np.asarray(a) for a in u], 1)


def _fly_planar(ld, p):
    """The planar divert guidance alone on the planar spacecraft (section 11)."""
    g = je.DivertGuidance(ld, dt=DT)
    x0 = je.SpacecraftState(*(jnp.asarray(v, float) for v in (-ld.z0, 0, ld.phi0, 0, 0, 0)))

    def body(c, k):
        x, s = c
        s, (f1, f2) = g.step(s, k * DT, x, p)
        return (je.spacecraft_advance(x, *je.clip_thrust(f1, f2, p), p, DT), s), x
    (xf, _), xs = jax.lax.scan(body, (x0, g.init(x0, p)), jnp.arange(round(ld.tf / DT)))
    return jax.tree_util.tree_map(lambda a, b: np.append(np.asarray(a), np.asarray(b)), xs, xf)


def test_without_a_divert_it_flies_the_rest_to_rest_cubic(x64, params):
    """Target never moved, no initial tilt: no horizontal demand, and the vertical one, 6 ZEM /
    t_go^2 - 2 ZEV/t_go from rest to rest, is the feedback form of h(t) = |z0| (1 - 3 s^2 +
    2 s^3), s = t/tf (written out). Sampled at dt = 0.01 s it departs at first order in dt:
    max 0.0152 m at t = 9.3 s (the planar law's figure), touchdown 1.5 mm (measured)."""
    z0, tf = -80.0, 16.0
    x, _ = _fly(divert_landing_3d(z0, tf, 0.0, 0.0, 0.0), params)
    s = np.arange(x.z.size) * DT / tf
    err = np.abs(-x.z - (-z0) * (1 - 3 * s**2 + 2 * s**3))
    assert err.max() <= 0.02 and err[-1] <= 0.002 and 0.25 <= s[np.argmax(err)] <= 0.75
    for k in ("x", "y", "phi", "theta", "psi"):
        assert np.max(np.abs(getattr(x, k))) == 0.0, k


def test_the_horizontal_axes_mirror_and_follow_the_planar_divert(x64, params):
    """A divert north (x1 = d, y1 = 0) is a divert east (0, d) with pitch = -roll (section 14:
    positive roll tilts the thrust toward +y, positive pitch toward -x), to rounding. The east
    divert follows the planar divert (section 11's small-perturbation plant, its guidance) to
    O(phi^2): measured max|y_3d - y_planar| 0.055 m, |phi| 0.014 rad, |h| 2.6 mm on a 50 m
    divert (roll up to 0.24 rad); both land within 5 mm."""
    z0, tf, d, t_div = -100.0, 20.0, 50.0, 8.0
    east, u_e = _fly(divert_landing_3d(z0, tf, 0.0, d, t_div), params)
    north, u_n = _fly(divert_landing_3d(z0, tf, d, 0.0, t_div), params)
    np.testing.assert_allclose(north.x, east.y, rtol=0, atol=1e-12)
    np.testing.assert_allclose(north.theta, -east.phi, rtol=0, atol=1e-12)
    np.testing.assert_allclose(north.z, east.z, rtol=0, atol=1e-12)
    assert np.max(np.abs(north.y)) == 0.0 and np.max(np.abs(east.x)) == 0.0
    assert np.max(np.abs(east.phi)) > 0.2
    pl = _fly_planar(je.divert_landing(z0, tf, d, t_div), params)
    assert np.max(np.abs(east.y - pl.y)) <= 0.1
    assert np.max(np.abs(east.phi - pl.phi)) <= 0.02
    assert np.max(np.abs(-east.z - pl.h)) <= 0.005
    assert abs(east.y[-1] - d) <= 0.005 and abs(pl.y[-1] - d) <= 0.005


def test_the_retarget_changes_nothing_before_t_div(x64, params):
    a, ua = _fly(divert_landing_3d(-80.0, 16.0, 30.0, -20.0, 6.0), params)
    b, ub = _fly(divert_landing_3d(-80.0, 16.0, -10.0, 25.0, 6.0), params)
    k = 600                                      # t_600 = 6.0 s = t_div: the first new command
    np.testing.assert_array_equal(ua[:k], ub[:k])
    np.testing.assert_array_equal(a.x[:k + 1], b.x[:k + 1])
    assert not np.array_equal(ua[k], ub[k]) and a.x[k + 1] != b.x[k + 1]


def _final(r, ld):
    n = np.round(np.asarray(ld.tf) / DT).astype(int)
    return je.SpacecraftState3D(*(np.asarray(a)[np.arange(len(n)), n] for a in r.spacecraft))


def _concat(a, b):
    return jax.tree_util.tree_map(lambda u, v: jnp.concatenate([u, v]), a, b)


def test_every_feasible_divert_lands_and_position_emulation_on_held_out_diverts(params):
    """The edge grid and 16 held-out diverts (sampled, default ranges) in one batch, default
    feedback gains, track="position" (float32). Landing (section 14) written out on the final
    states. Default gains, not tuned (issue 18's targets after tuning: horizontal <= 0.5 m,
    max|e_z| <= 0.05 m): measured held-out horizontal 0.108 m, max|e_z| 0.0480 m; on the edge
    grid 0.334 m and 0.0702 m, both at tf = 10 s with the envelope's peak descent and a 24.5 m
    divert north at t_div = 3 s (the lateral rule's limit; the pitch stick saturates 3% of the
    steps); the grid's other bearings stay within 0.21 m and 0.057 m (the planar edge
    figure is 0.0566 m)."""
    grid, held = _edge_grid(), sample_diverts_3d(jax.random.PRNGKey(18), np.arange(16),
                                                DivertRanges3D())
    ld = _concat(grid, held)
    r = je.simulate(ld, G, params, **POS)
    x = _final(r, ld)
    miss = np.hypot(x.x - np.asarray(ld.x1), x.y - np.asarray(ld.y1))
    speed = np.sqrt(x.vx**2 + x.vy**2 + x.vz**2)
    landed = (miss <= 0.5) & (np.abs(x.z) <= 0.5) & (speed <= 0.5)
    assert landed.all(), np.flatnonzero(~landed)
    rep = scenario_type(ld).landing(ld, x)                      # the adapter's report agrees
    np.testing.assert_allclose(rep.miss, miss, rtol=1e-5, atol=1e-6)
    assert bool(np.all(rep.landed)) and not bool(np.any(r.diverged))
    e = je.tracking_errors(r)
    hor, ez = np.asarray(e.max_ehor), np.asarray(e.max_ez)
    d = np.hypot(np.asarray(r.x_h - r.x_s), np.asarray(r.y_h - r.y_s))
    np.testing.assert_allclose(hor, np.max(np.where(np.asarray(r.valid), d, 0.0), axis=1),
                               rtol=1e-5)
    n = grid.shape[0]
    assert hor[n:].max() <= 0.5 and ez[n:].max() <= 0.05       # held out
    assert hor[:n].max() <= 0.5 and ez[:n].max() <= 0.08       # the envelope's edges
    assert np.asarray(e.max_etheta).max() > 0.1                  # the helicopter tilts its own way


@pytest.fixture(scope="module")
def flown64():
    """Two held-out diverts flown with track="position" in float64 (one with a tilted start)."""
    with jax.enable_x64(True):
        ld = divert_landing_3d(np.array([-80.0, -60.0]), np.array([16.0, 14.0]),
                               np.array([40.0, -20.0]), np.array([-30.0, 10.0]),
                               np.array([6.0, 4.0]), np.array([0.0, 0.1]), np.array([0.0, -0.1]))
        r = je.simulate(ld, G, je.paper_params(), **POS)
        e = je.tracking_errors(r)
        return ld, jax.tree_util.tree_map(np.asarray, r), jax.tree_util.tree_map(np.asarray, e)


def test_recorded_thrusts_and_sticks_replay_through_the_independent_plants(flown64):
    ld, r, e = flown64
    assert float(np.max(e.max_ehor)) <= 0.5 and float(np.max(e.max_ez)) <= 0.05
    for i in range(2):
        n = int(round(float(ld.tf[i]) / DT))
        thrust = np.stack([getattr(r, k)[i, :n] for k in ("f1", "f2", "f3", "f4",
                                                                   "n_yaw")], 1)
        sticks = np.stack([getattr(r, f"delta_{k}")[i, :n] for k in ("coll", "roll", "pitch",
                                                                      "yaw")], 1)
        xs0 = np.array([0, 0, ld.z0[i], 0, 0, 0, ld.phi0[i], ld.pitch0[i], 0, 0, 0, 0], float)
        xh0 = np.append(xs0, [float(je.paper_params().theta_hover), 0.0])
        xs, xh = replay_3d(xs0, xh0, thrust, sticks, spec_params_3d("paper"))
        np.testing.assert_allclose(np.stack([a[i, :n + 1] for a in r.spacecraft], 1), xs,
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.stack([a[i, :n + 1] for a in r.helicopter], 1), xh,
                                   rtol=0, atol=1e-9)
    assert np.ptp(r.x_h[0]) > 30 and np.ptp(r.y_h[0]) > 20 and np.ptp(r.theta_h[0]) > 0.1


def _window_motion(ld, r, k0, P, w=0.05):
    """The spacecraft's continuous closed-loop motion around t_k0 under the built-in guidance
    (its commands moving at the rate of their own update, as the loop's field), from the
    rollout's state at k0: `solve_ivp` (DOP853, rtol 1e-13) of the independent plant."""
    from scipy.integrate import solve_ivp
    p = je.paper_params()
    gd = DivertGuidance3D(ld, dt=DT)
    X = [a[0] for a in r.spacecraft]
    xs = lambda k: je.SpacecraftState3D(*(jnp.asarray(a[k]) for a in X))
    cmd = jax.jit(lambda st, t, x: gd.commands(st, t, x, p)[0])
    st = gd.init(xs(0), p)
    for k in range(k0):                          # the guidance's state at step k0, as in the loop
        st = cmd(st, k * DT, xs(k))
    step = jax.jit(lambda a, b, t, x: gd.step(st._replace(phi_cmd=a, theta_cmd=b), t, x, p))

    def rhs(t, v):
        new, u = step(v[12], v[13], t, je.SpacecraftState3D(*v[:12]))
        return np.concatenate([spacecraft3d_rhs(v[:12], [float(a) for a in u], P),
                               [(float(new.phi_cmd) - v[12]) / DT,
                                (float(new.theta_cmd) - v[13]) / DT]])
    t0 = k0 * DT
    v0 = np.array([a[k0] for a in X] + [float(st.phi_cmd), float(st.theta_cmd)])
    back, fwd = (solve_ivp(rhs, (t0, t0 + d * w), v0, method="DOP853", rtol=1e-13,
                           atol=1e-13, dense_output=True) for d in (-1, 1))
    tau = np.linspace(t0 - w, t0 + w, 201)
    V = np.where(tau < t0, back.sol(np.minimum(tau, t0)), fwd.sol(np.maximum(tau, t0)))
    rates = np.array([rhs(u, V[:, i])[12:] for i, u in enumerate(tau)])
    return tau - t0, V, rates


def test_position_inversion_equals_derivatives_of_the_integrated_motion(x64, flown64):
    """The loop's reference sticks at t = 10 s (4 s after a 50 m divert north-west, both
    commands following their demand, not rate-limited) against section 14.3's position
    inversion written out here on a degree-13 fit of the integrated x, y, z: the helicopter's
    specific thrust f = a_s - g_h e3 - diag(x_u, y_v, z_w) v_s, its roll and pitch at psi_s,
    Gamma = m_h T_h/(cos phi cos theta), Eq. 7 solved; those fitted again (degree 11) for
    their derivatives, the body rates of (phi_t, theta_t, psi_s) from the Euler rates, and
    Eq. 7 / the body-rate equations inverted. Measured rel 5e-10 (collective), 1.1e-6 (roll),
    5.5e-7 (pitch), 4e-8 (yaw); the Euler-rate form instead of the body rates moves the roll
    stick by 6e-2."""
    ld, r, _ = flown64
    P, k0 = spec_params_3d("paper"), 1000
    one = divert_landing_3d(*(float(np.asarray(getattr(ld, f))[0]) for f in
                              ("z0", "tf", "x1", "y1", "t_div")))
    s, V, rates = _window_motion(one, r, k0, P)
    assert np.all((np.abs(rates) > 0.01) & (np.abs(rates) < 0.5))      # smooth: not limited
    fit = lambda y, deg: np.polynomial.Polynomial.fit(s, y, deg)
    pos = [fit(V[i], 13) for i in range(3)]
    v, a = [q.deriv(1)(s) for q in pos], [q.deriv(2)(s) for q in pos]
    psi = V[8]
    fx, fy = a[0] - P["x_u"] * v[0], a[1] - P["y_v"] * v[1]
    t_h = -(a[2] - P["g_h"] - P["z_w"] * v[2])
    f_fwd, f_right = np.cos(psi) * fx + np.sin(psi) * fy, -np.sin(psi) * fx + np.cos(psi) * fy
    phi, theta = np.arctan2(f_right, np.hypot(f_fwd, t_h)), np.arctan2(-f_fwd, t_h)
    assert 0.1 < np.abs(phi).min() and np.abs(phi).max() < 1 and np.abs(theta).max() < 1
    gamma = P["m_h"] * t_h / (np.cos(phi) * np.cos(theta))
    th_c = 3 * gamma / (P["k_nl"] * P["c_atm"] ** 3) + 1.5 / P["c_atm"]
    A = {k: fit(y, 11) for k, y in (("phi", phi), ("theta", theta), ("psi", psi))}
    ang = {k: q(s) for k, q in A.items()}
    dot = {k: q.deriv(1)(s) for k, q in A.items()}
    body = (dot["phi"] - dot["psi"] * np.sin(ang["theta"]),
            dot["theta"] * np.cos(ang["phi"]) + dot["psi"] * np.cos(ang["theta"])
            * np.sin(ang["phi"]),
            dot["psi"] * np.cos(ang["theta"]) * np.cos(ang["phi"]) - dot["theta"]
            * np.sin(ang["phi"]))
    (p0, dp), (q0, dq), (r0, dr) = ((float(fit(b, 11)(0)), float(fit(b, 11).deriv(1)(0)))
                                    for b in body)
    th0, dth, d2th = (float(fit(th_c, 11).deriv(j)(0)) for j in range(3))
    i0 = len(s) // 2
    want = dict(
        coll=(d2th + P["act_a1"] * dth + P["act_a0"] * th0) / P["act_b0"],
        roll=(dp + P["k13"] * p0) / P["k12"], pitch=(dq + P["k15"] * q0) / P["k14"],
        yaw=(dr + P["k17"] * r0 - P["k_qz"] * (gamma[i0] - P["m_h"] * P["g_h"])) / P["k16"])
    for k, tol in (("coll", 1e-8), ("roll", 2e-5), ("pitch", 2e-5), ("yaw", 2e-6)):
        assert float(getattr(r, f"delta_{k}ref")[0, k0]) == pytest.approx(want[k], rel=tol), k
    euler = (float(A["phi"].deriv(2)(0)) + P["k13"] * float(A["phi"].deriv(1)(0))) / P["k12"]
    assert abs(euler / want["roll"] - 1) > 100 * 2e-5      # the body-rate terms matter here


def test_csv_reads_and_names_the_bad_row(tmp_path):
    def write(text):
        p = tmp_path / "s.csv"
        p.write_text(text)
        return str(p)
    ld = read_scenarios_3d(write("z0,tf,x1,y1,t_div,pitch0\n-80,16,30,-20,6,0.1\n"
                                 "-40,12,0,5,0,0\n"))
    assert ld.shape == (2,) and float(ld.y1[0]) == -20.0
    assert float(ld.pitch0[0]) == pytest.approx(0.1)
    assert float(ld.phi0[1]) == 0.0
    for text, match in (
            ("z0,tf,y1,t_div\n-80,16,30,6\n", "needs a header with columns z0,tf,x1,y1,t_div"
                                              ".*missing \\['x1'\\]"),
            ("z0,tf,x1,y1,t_div\n", "it has no rows"),
            ("z0,tf,x1,y1,t_div\n-80,16,1,1,6\n-80,16,x,1,6\n", "row 2: non-numeric"),
            ("z0,tf,x1,y1,t_div\n-80,16,1,1,6\n-80,16,1,nan,6\n", "row 2: non-finite"),
            ("z0,tf,x1,y1,t_div\n-80,16,1,1,16\n", "row 1: t_div = 16.0 must be < tf"),
            ("z0,tf,x1,y1,t_div\n-80,16,1,1,6\n-80,16,1,1,6\n-50,14,40,40,4\n",
             "row 3: infeasible: 6 sqrt\\(x1\\^2 \\+ y1\\^2\\)/\\(tf - t_div\\)\\^2 = 3.39 > 3"),
            ("z0,tf,x1,y1,t_div\n-110,11,0,0,0\n", "row 1: beyond the position-emulation "
                                                   "envelope: peak descent 1.5\\|z0\\|/tf = 15"),
            ("z0,tf,x1,y1,t_div\n10,11,0,0,0\n", "row 1: needs z0 < 0")):
        with pytest.raises(ValueError, match=match):
            read_scenarios_3d(write(text))
    with pytest.raises(ValueError, match="cannot read scenarios file"):
        read_scenarios_3d(str(tmp_path / "missing.csv"))


def test_bad_input_is_refused_with_messages(params):
    for kw, match in ((dict(z0=-400.0, tf=10.0, x1=0.0, y1=0.0, t_div=0.0), "6\\|z0\\|/tf"),
                      (dict(z0=-50.0, tf=10.0, x1=0.0, y1=0.0, t_div=7.0), "tf - t_div"),
                      (dict(z0=-50.0, tf=10.0, x1=40.0, y1=40.0, t_div=0.0), "sqrt\\(x1"),
                      (dict(z0=-50.0, tf=10.0, x1=0.0, y1=0.0, t_div=-1.0), "t_div"),
                      (dict(z0=50.0, tf=10.0, x1=0.0, y1=0.0, t_div=0.0), "z0 must be < 0"),
                      (dict(z0=-50.0, tf=10.0, x1=np.inf, y1=0.0, t_div=0.0), "x1 must be "
                                                                              "finite")):
        with pytest.raises(ValueError, match=match):
            divert_landing_3d(**kw)
    assert divert3d_refusal(-53.5, 10.0, 0.0, 0.0, 0.0).startswith(
        "beyond the position-emulation envelope: peak descent 1.5|z0|/tf = 8.03 m/s")
    with pytest.raises(ValueError, match="scenario 2 \\(z0 -110, tf 11, x1 0, y1 0, t_div 0\\)"
                                         ": beyond the position"):
        check_diverts_3d(divert_landing_3d(np.array([-40.0, -110.0]), np.array([10.0, 11.0]),
                                           0.0, 0.0, 0.0))
    for kw, match in ((dict(max_descent=8.5), "max_descent must lie in"),
                      (dict(distance=(-1.0, 10.0)), "distance range must be >= 0"),
                      (dict(distance=(60.0, 80.0)), "no scenario at tf = 10 s may be flown"),
                      (dict(z0=(-150.0, -100.0), tf=(10.0, 12.0)), "beyond the position")):
        with pytest.raises(ValueError, match=match):
            DivertRanges3D(**kw)
    ld = divert_landing_3d(-50.0, 10.0, 5.0, 5.0, 1.0)
    with pytest.raises(TypeError, match="Gains3D.*planar gains"):
        je.simulate(ld, je.default_gains("feedback"), params, **POS)
    with pytest.raises(ValueError, match='needs reference="spacecraft"'):
        je.simulate(ld, G, params, mode="feedback")
    with pytest.raises(ValueError, match="needs mode"):
        je.simulate(ld, je.default_gains_3d("paper"), params,
                    **{**POS, "mode": "paper"})
    with pytest.raises(ValueError, match='inversion="coupled"'):
        je.simulate(ld, G, params, **{**POS, "inversion": "linear"})
    with pytest.raises(ValueError, match="adapt='disturbance' is not available in 3-D"):
        je.simulate(ld, G, params, **POS, adapt="disturbance")
