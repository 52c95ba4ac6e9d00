"""The three-dimensional spacecraft (docs/model.md section 14) against independent references:
solve_ivp, rigid-body conservation laws, the planar spacecraft, hand formulas."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

import jaxemu as je

S = je.SpacecraftState3D


def _rk4(x0, us, params, dt):
    """States after each of len(us) RK4 steps with the inputs us[k] held; (n, 12)."""
    step = jax.jit(lambda x, u: (je.spacecraft3d_advance(x, tuple(u), params, dt),) * 2)
    _, xs = jax.lax.scan(step, x0, jnp.asarray(us))
    return np.stack([np.asarray(v) for v in xs], -1)


def _scipy(x0, us, params, dt):
    """The same zero-order-hold inputs integrated interval by interval (DOP853)."""
    f = jax.jit(lambda s, u: jnp.stack(je.spacecraft3d_dynamics(S(*s), tuple(u), params)))
    x, out = np.array([float(v) for v in x0]), []
    for u in np.asarray(us):
        x = solve_ivp(lambda t, s: np.asarray(f(s, u)), (0.0, dt), x, method="DOP853",
                      rtol=1e-12, atol=1e-12).y[:, -1]
        out.append(x)
    return np.array(out)


def _profile(n, dt):
    """Thrusts around hover with roll, pitch and yaw moments, and a yaw torque."""
    t = np.arange(n) * dt
    q = 350 * 9.81 / 4
    return np.stack([q * (1 + 0.2 * np.sin(1.3 * t)), q * (1 + 0.15 * np.cos(0.7 * t)),
                     q * (1 + 0.1 * np.sin(0.9 * t + 1)), q * (1 - 0.1 * np.cos(1.1 * t)),
                     60 * np.sin(0.5 * t)], -1)


def _x0():
    return S(1.0, -2.0, -150.0, 0.5, -0.3, 1.0, 0.3, -0.2, 0.4, 0.05, -0.1, 0.08)


def test_open_loop_matches_solve_ivp(x64, params):
    dt, n = 0.02, 100
    us = _profile(n, dt)
    np.testing.assert_allclose(_rk4(_x0(), us, params, dt)[-1], _scipy(_x0(), us, params, dt)[-1],
                               rtol=1e-7, atol=1e-7)


def test_fourth_order_convergence(x64, params):
    """Global error of RK4 over 4 s against solve_ivp (rtol 1e-12), the held inputs fixed on a
    0.2 s grid: each halving of dt divides it by ~16 (order > 3.7; measured ratios 18, 17)."""
    coarse = _profile(20, 0.2)
    ref = _scipy(_x0(), coarse, params, 0.2)[-1]
    errs = [np.max(np.abs(_rk4(_x0(), np.repeat(coarse, m, 0), params, 0.2 / m)[-1] - ref))
            for m in (1, 2, 4)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.7), (errs, orders)


@pytest.mark.parametrize("preset", ["paper", "mars"])
def test_hover_is_held_to_1e_12(x64, preset):
    """Extended Eq. 6 on a hover 'trajectory' (zf = z0) from rest, level, at any (x, y):
    every state stays within 1e-12 of its start over 10 s (1000 RK4 steps; measured 0)."""
    params = je.paper_params() if preset == "paper" else je.mars_params()
    ctrl = je.trajectory_controller_3d(je.landing_trajectory_3d(-100.0, 0.0, 0.0, 10.0,
                                                                zf=-100.0))
    x0 = je.spacecraft3d_at_rest(100.0, 0.0, 0.0, params, x0=3.0, y0=-4.0)
    body = lambda x, t: je.spacecraft3d_step(x, t, params, dt=0.01, controller=ctrl)
    xf, xs = jax.jit(lambda x: jax.lax.scan(lambda x, t: (body(x, t)[0], x), x,
                                            jnp.arange(1000) * 0.01))(x0)
    dev = max(float(jnp.max(jnp.abs(jnp.append(a, b) - c))) for a, b, c in zip(xs, xf, x0))
    assert dev <= 1e-12, dev
    f = ctrl(0.0, x0, params)
    np.testing.assert_allclose(np.asarray(f[:4]), 350 * params.g_s / 4, rtol=1e-14)
    assert float(f[4]) == 0.0


def test_torque_free_body_conserves_angular_momentum_and_energy(x64, params):
    """No thrust, no torque, ixx_s != iyy_s != izz_s (250, 300, 400), a tumbling start: the
    inertial angular momentum R I w and the energy w.I w / 2 stay constant. RK4 at dt = 0.01
    for 20 s; tolerance 1e-9 relative (the method's error, |w| dt ~ 0.007; measured 1.4e-10
    on R I w, 5e-14 on the energy); a wrong gyroscopic term or Euler kinematics drifts by
    1e-2 or more."""
    I = np.diag([params.ixx_s, params.iyy_s, params.izz_s])
    x0 = S(0.0, 0.0, -100.0, 0.0, 0.0, 0.0, 0.2, -0.3, 0.5, 0.25, -0.35, 0.5)
    xs = _rk4(x0, np.zeros((2000, 5)), params, 0.01)
    xs = np.vstack([np.array([float(v) for v in x0]), xs])
    w = xs[:, 9:12]
    R = Rotation.from_euler("ZYX", xs[:, [8, 7, 6]]).as_matrix()      # independent of the library
    H = np.einsum("nij,jk,nk->ni", R, I, w)
    E = 0.5 * np.einsum("ni,ij,nj->n", w, I, w)
    assert np.max(np.abs(xs[:, 7])) < 1.4                             # clear of gimbal lock
    assert np.ptp(w[:, :2], axis=0).min() > 0.5                       # the body really tumbles
    assert np.max(np.linalg.norm(H - H[0], axis=1)) <= 1e-9 * np.linalg.norm(H[0])
    assert np.max(np.abs(E - E[0])) <= 1e-9 * E[0]


@pytest.mark.parametrize("angle, axis, sign", [("phi", 1, +1), ("theta", 0, -1)])
def test_positive_roll_thrusts_toward_plus_y_and_pitch_toward_minus_x(x64, params, angle, axis,
                                                                      sign):
    """Hover thrust at 0.1 rad of roll (pitch): the acceleration is (Z/m_s) sin(0.1) toward +y
    (toward -x), the vertical one g_s - (Z/m_s) cos(0.1)."""
    x = S(*([0.0] * 12))._replace(**{angle: 0.1})
    Z = 350 * 9.81
    d = je.spacecraft3d_dynamics(x, (Z / 4,) * 4 + (0.0,), params)
    acc = np.array([float(d.vx), float(d.vy), float(d.vz)])
    ref = np.zeros(3)
    ref[axis] = sign * Z / 350 * np.sin(0.1)
    ref[2] = 9.81 - Z / 350 * np.cos(0.1)
    np.testing.assert_allclose(acc, ref, atol=1e-13)


def test_thrusters_roll_right_and_pitch_nose_up(x64, params):
    """F1 > F2 rolls right (dp/dt = arm (F1 - F2)/ixx_s), F3 > F4 pitches nose up, N yaws."""
    x = S(*([0.0] * 12))
    d = je.spacecraft3d_dynamics(x, (110.0, 100.0, 130.0, 100.0, 8.0), params)
    assert float(d.p) == pytest.approx(1.2 * 10 / 250, rel=1e-14)
    assert float(d.q) == pytest.approx(1.2 * 30 / 300, rel=1e-14)
    assert float(d.r) == pytest.approx(8.0 / 400, rel=1e-14)
    Z, L, M = je.thrust_to_wrench_3d(*je.wrench_to_thrust_3d(3000.0, 120.0, -80.0, params), params)
    np.testing.assert_allclose([float(Z), float(L), float(M)], [3000.0, 120.0, -80.0], rtol=1e-14)


def test_level_descent_equals_the_planar_spacecraft(x64, params):
    """Roll = pitch = 0: section 14's plant and controller reduce to section 2's (h = -z,
    w = -vz); a 10 s landing from 150 m agrees with the planar closed loop to 1e-9 m."""
    tr3 = je.landing_trajectory_3d(-150.0, 0.0, 0.0, 10.0)
    tr2 = je.landing_trajectory(-150.0, 0.0, 10.0)
    c3, c2 = je.trajectory_controller_3d(tr3), je.trajectory_controller(tr2)
    ts = jnp.arange(1000) * 0.01
    run3 = lambda x: jax.lax.scan(
        lambda x, t: (je.spacecraft3d_step(x, t, params, dt=0.01, controller=c3)[0], x), x, ts)[1]
    run2 = lambda x: jax.lax.scan(
        lambda x, t: (je.spacecraft_step(x, t, params, dt=0.01, controller=c2)[0], x), x, ts)[1]
    x3 = jax.jit(run3)(je.spacecraft3d_at_rest(150.0, 0.0, 0.0, params))
    x2 = jax.jit(run2)(je.plants.spacecraft.spacecraft_at_rest(150.0, 0.0, params))
    np.testing.assert_allclose(-np.asarray(x3.z), np.asarray(x2.h), atol=1e-9)
    np.testing.assert_allclose(-np.asarray(x3.vz), np.asarray(x2.w), atol=1e-9)
    for f in ("x", "y", "vx", "vy", "phi", "theta", "psi", "p", "q", "r"):
        assert float(jnp.max(jnp.abs(getattr(x3, f)))) == 0.0, f


def _closed_loop_3d(tr, params, n):
    ctrl = je.trajectory_controller_3d(tr)
    x0 = je.spacecraft3d_at_rest(-tr.z0, tr.phi0, tr.pitch0, params)
    return jax.jit(lambda x: jax.lax.scan(
        lambda x, t: (je.spacecraft3d_step(x, t, params, dt=0.01, controller=ctrl)[0], x),
        x, jnp.arange(n) * 0.01))(x0)[1]


def test_controller_tracks_roll_pitch_and_decouples_height(x64, params):
    """Extended Eq. 6 on a tilted landing (z0 -100 m, roll 0.3 -> 0, pitch -0.25 -> 0, 12 s).
    Z / (cos phi cos theta) makes the vertical channel independent of the attitude in
    continuous time, so the height history equals the level landing's (which equals the planar
    spacecraft's, above) to 5e-4 m (the thrust is held over each step while the attitude turns:
    measured 9e-5 m; without the division the craft sinks by metres). Roll and pitch follow
    Eq. 2's lines within 0.005 rad (the cascade's lag on a ramp, ~ rate / k_p = 0.003 rad;
    measured 0.002); yaw, pushed by the Euler-rate cross term (q sin phi) / cos theta and
    pulled back by k_psi, stays within 0.01 rad of 0 (measured 0.0055) while the craft flies
    ~150 m sideways."""
    tr = je.landing_trajectory_3d(-100.0, 0.3, -0.25, 12.0)
    xs = _closed_loop_3d(tr, params, 1200)
    level = _closed_loop_3d(je.landing_trajectory_3d(-100.0, 0.0, 0.0, 12.0), params, 1200)
    np.testing.assert_allclose(np.asarray(xs.z), np.asarray(level.z), rtol=0, atol=5e-4)
    ts = jnp.arange(1200) * 0.01
    e_phi = float(jnp.max(jnp.abs(xs.phi - tr.roll(ts).phi)))
    e_theta = float(jnp.max(jnp.abs(xs.theta - tr.pitch(ts).theta)))
    assert e_phi < 0.005 and e_theta < 0.005, (e_phi, e_theta)
    assert float(jnp.max(jnp.abs(xs.psi))) < 0.01
    assert float(jnp.hypot(xs.x[-1], xs.y[-1])) > 100.0


def test_controller_limits_and_recomputed_wrench(x64):
    """Thrusts clipped to [f_min, f_max], the yaw torque to +-n_max; the plant's Z, L, M come
    from the clipped thrusts."""
    p = je.mars_params(f_max=500.0, n_max=50.0)
    tr = je.landing_trajectory_3d(-100.0, 0.0, 0.0, 10.0, zf=-100.0)
    x = je.spacecraft3d_at_rest(100.0, 0.0, 0.0, p)._replace(psi=1.0, p=0.5)
    f1, f2, f3, f4, n = je.trajectory_controller_3d(tr)(0.0, x, p)
    # p = 0.5 rad/s: L = -ixx_s k_p 0.5 = -1000 N m, so F1 = Z/4 - 417 < f_min = 0 and
    # F2 = Z/4 + 417 > f_max; psi = 1: N = -izz_s k_r k_psi = -1600 N m, beyond n_max
    assert (float(f1), float(f2), float(n)) == (0.0, 500.0, -50.0)
    np.testing.assert_allclose([float(f3), float(f4)], 350 * 3.711 / 4, rtol=1e-14)
    x2, out = je.spacecraft3d_step(x, 0.0, p, dt=0.01, controller=lambda t, x, p: (
        1e4, -1e4, 250.0, 100.0, 1e3))
    assert tuple(map(float, out)) == (500.0, 0.0, 250.0, 100.0, 50.0)
    d = je.spacecraft3d_dynamics(x, tuple(out), p)
    assert float(d.p) == pytest.approx((1.2 * 500 + (300 - 400) * 0.0) / 250, rel=1e-14)


def test_trajectory3d_reuses_the_planar_height_and_roll(x64):
    tr = je.landing_trajectory_3d(-120.0, 0.4, -0.3, 9.0, zf=-5.0, phif=0.1, pitchf=0.05)
    pl = je.landing_trajectory(-120.0, 0.4, 9.0, zf=-5.0, phif=0.1)
    t = jnp.linspace(0.0, 9.0, 7)
    for a, b in zip(tr.height(t), pl.height(t)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.asarray(tr.roll(t).phi), np.asarray(pl.roll(t).phi))
    th = tr.pitch(t)
    np.testing.assert_allclose(np.asarray(th.theta), -0.3 + (0.05 + 0.3) / 9.0 * np.asarray(t),
                               atol=1e-15)
    assert float(th.dtheta[0]) == pytest.approx(0.35 / 9.0) and float(jnp.max(jnp.abs(th.d2theta))) == 0
    assert float(jnp.max(jnp.abs(jnp.stack(tr.yaw(t))))) == 0.0
    batch = je.landing_trajectory_3d(np.array([-50.0, -80.0]), 0.1, 0.0, 10.0)
    assert batch.shape == (2,)
    with pytest.raises(ValueError, match="tf must be > 0"):
        je.landing_trajectory_3d(-50.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="pitch0 must be finite"):
        je.landing_trajectory_3d(-50.0, 0.0, np.nan, 10.0)


def test_component_steps_like_the_function(x64, params):
    sc = je.Spacecraft3D(dt=0.02)
    x0 = sc.init(50.0, 0.1, -0.1, params)
    u = tuple(_profile(1, 0.02)[0])
    x1, prev = sc.step(x0, u, params)
    assert prev is x0
    ref = je.spacecraft3d_advance(x0, u, params, 0.02)
    for a, b in zip(x1, ref):
        assert float(a) == float(b)
    assert float(x0.z) == -50.0 and float(x0.theta) == -0.1


def test_section_14_constants_presets_and_params_files(tmp_path):
    """Section 14's constants in both presets (n_max inf in paper, 200 N m in mars), checked
    like the others, and params files: a file written before they existed reads with their
    defaults, and n_max = inf round-trips as the string "inf"."""
    import json
    from jaxemu.io.paramsfile import ParamsFileError, load_params_file, write_params_file
    new = dict(iyy_s=300.0, izz_s=400.0, k_theta=2.0, k_q=8.0, k_psi=1.0, k_r=4.0, k14=64.0,
               k15=6.0, k16=40.0, k17=4.0, k_qz=0.02, x_u=-0.12, pitch_min=-0.14,
               pitch_max=0.14, yaw_min=-0.2, yaw_max=0.2)
    for p, n_max in ((je.paper_params(), np.inf), (je.mars_params(), 200.0)):
        assert {k: getattr(p, k) for k in new} == new and p.n_max == n_max
    for kw, match in (({"iyy_s": 0.0}, "iyy_s must be > 0"), ({"k16": -1.0}, "k16 must be > 0"),
                      ({"k15": -1.0}, "k15 must be >= 0"), ({"n_max": np.nan}, "n_max must be"),
                      ({"pitch_min": 0.2}, "pitch_min must be < params.pitch_max"),
                      ({"yaw_max": -0.3}, "yaw_min must be < params.yaw_max")):
        with pytest.raises(ValueError, match=match):
            je.paper_params(**kw)
    old = {k: v for k, v in json.loads(json.dumps(
        {k: (str(v) if np.isinf(v) else v) for k, v in vars(je.mars_params(m_h=14.0)).items()}
    )).items() if k not in new and k != "n_max"}
    (tmp_path / "old.json").write_text(json.dumps({"params": old}))
    got = load_params_file(str(tmp_path / "old.json"))["params"]
    assert got.m_h == 14.0 and got.g_s == 3.711 and got.iyy_s == 300.0 and got.n_max == np.inf
    write_params_file(str(tmp_path / "p.json"), je.paper_params())
    assert json.loads((tmp_path / "p.json").read_text())["params"]["n_max"] == "inf"
    assert load_params_file(str(tmp_path / "p.json"))["params"] == je.paper_params()
    (tmp_path / "bad.json").write_text(json.dumps({"params": {"k_qz": "inf"}}))
    with pytest.raises(ParamsFileError, match="k_qz must be a number"):
        load_params_file(str(tmp_path / "bad.json"))
