"""The three-dimensional helicopter (docs/model.md section 14) against independent references:
the planar helicopter (bit for bit), solve_ivp, hand formulas, and a finite-difference
linearisation against `transfer_functions`."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxemu as je

H = je.HelicopterState3D


def _fly3(x0, sticks, params, dt, wind=None):
    """States x_0 .. x_{n-1} (before each step's input), jitted scan of helicopter3d_step."""
    u = je.Sticks3D(*map(jnp.asarray, sticks))
    if wind is not None:
        u = je.HelicopterInput3D(u, je.Wind3D(*map(jnp.asarray, wind)))
    step = lambda x, u: je.helicopter3d_step(x, u, params, dt=dt)
    return jax.jit(lambda x, u: jax.lax.scan(step, x, u))(x0, u)


def _fly2(x0, sticks, params, dt, wind=None):
    u = je.Sticks(*map(jnp.asarray, sticks))
    if wind is not None:
        u = je.HelicopterInput(u, je.Wind(*map(jnp.asarray, wind)))
    step = lambda x, u: je.helicopter_step(x, u, params, dt=dt)
    return jax.jit(lambda x, u: jax.lax.scan(step, x, u))(x0, u)


def _planar_sticks(n, dt):
    t = np.arange(n) * dt
    return 0.11 + 0.02 * np.sin(2.0 * t), 0.01 * np.cos(1.5 * t)


#: planar field -> (3-D field, sign): h = -z, v = -vz (altitude and climb rate), the rest as is
MAP = {"h": ("z", -1), "v": ("vz", -1), "phi": ("phi", 1), "p": ("p", 1),
       "theta0": ("theta0", 1), "dtheta0": ("dtheta0", 1), "y": ("y", 1), "v_y": ("vy", 1)}


def _in_the_plane(dtype, gusts):
    """k_qz = 0, the plane's initial state (x = theta = psi = 0, at rest there), planar sticks
    (delta_pitch = delta_yaw = 0), 400 steps of 0.01 s: every planar state equals its 3-D
    counterpart exactly (h = -z, v = -vz, v_y = vy; with gusts, the planar wind (w up, v
    east) is the 3-D wind (0, v, -w)), and x, vx, theta, q, psi, r stay exactly 0."""
    with jax.enable_x64(dtype == "float64"):
        params = je.paper_params(k_qz=0.0)
        n, dt = 400, 0.01
        coll, roll = _planar_sticks(n, dt)
        t = np.arange(n) * dt
        wind2 = (0.8 * np.sin(0.7 * t), -1.1 * np.cos(0.4 * t)) if gusts else None
        wind3 = (np.zeros(n), wind2[1], -wind2[0]) if gusts else None
        x2f, x2 = _fly2(je.helicopter_init(80.0, 0.2, params), (coll, roll), params, dt, wind2)
        x3f, x3 = _fly3(je.helicopter3d_init(80.0, 0.2, 0.0, params),
                        (coll, roll, np.zeros(n), np.zeros(n)), params, dt, wind3)
        for f2, (f3, sign) in MAP.items():
            a = np.concatenate([np.asarray(getattr(x2, f2)), [np.asarray(getattr(x2f, f2))]])
            b = np.concatenate([np.asarray(getattr(x3, f3)), [np.asarray(getattr(x3f, f3))]])
            assert a.dtype == np.dtype(dtype)
            np.testing.assert_array_equal(a, sign * b, err_msg=f2)
        for f in ("x", "vx", "theta", "q", "psi", "r"):
            assert float(jnp.max(jnp.abs(getattr(x3, f)))) == 0.0, f
        assert float(x2f.y) > 5.0 and abs(float(x2f.h) - 80.0) > 0.5   # it really flew


CASES = [(d, g) for d in ("float64", "float32") for g in (False, True)]


def in_the_plane_cases():
    """Every case of `_in_the_plane`: {"dtype-gusts": "" if it holds, else the failure}."""
    out = {}
    for dtype, gusts in CASES:
        try:
            _in_the_plane(dtype, gusts)
            out[f"{dtype}-{gusts}"] = ""
        except AssertionError as e:
            out[f"{dtype}-{gusts}"] = str(e)[:2000]
    return out


@pytest.fixture(scope="module")
def in_the_plane():
    """The cases under the compiler users run, in a child interpreter without the suite's
    compiler settings (tests/conftest.py: TEST_XLA_FLAGS and JAX_DISABLE_MOST_OPTIMIZATIONS):
    the legacy emitters round the two programs apart in the last bit, the default compiler
    does not."""
    from conftest import run_with_default_compiler
    return run_with_default_compiler("test_helicopter3d", "in_the_plane_cases")


@pytest.mark.parametrize("dtype,gusts", CASES)
def test_in_the_plane_it_is_the_planar_helicopter_bit_for_bit(dtype, gusts, in_the_plane):
    """`_in_the_plane` holds exactly (XLA's default flags, in a child interpreter)."""
    assert in_the_plane[f"{dtype}-{gusts}"] == ""


def test_torque_reaction_yaws_a_climbing_helicopter(x64):
    """The default k_qz: thrust above m_h g_h (collective up) yaws the body toward +psi at the
    rate k_qz (Gamma - m_h g_h) first (and the plane is left: that is why equality needs
    k_qz = 0)."""
    params = je.paper_params()
    x = je.helicopter3d_init(50.0, 0.0, 0.0, params)._replace(theta0=params.theta_hover + 0.01)
    d = je.helicopter3d_dynamics(x, (0.0, 0.0, 0.0, 0.0), params)
    gamma = params.k_nl * (params.c_atm**3 / 3 * (params.theta_hover + 0.01) - params.c_atm**2 / 2)
    assert float(d.r) == pytest.approx(0.02 * (gamma - 15 * 9.81), rel=1e-12) and float(d.r) > 0


@pytest.mark.parametrize("preset", ["paper", "mars"])
def test_hover_is_held_to_1e_12(x64, preset):
    """Trim sticks (delta_coll = theta_hover act_a0/act_b0, the others 0) from hover at any
    heading: every state within 1e-12 of its start over 10 s (1000 RK4 steps), with the
    default k_qz (the torque reaction vanishes at Gamma = m_h g_h; measured 2.4e-15)."""
    params = je.paper_params() if preset == "paper" else je.mars_params()
    x0 = je.helicopter3d_init(100.0, 0.0, 0.0, params, x0=2.0, y0=-3.0)._replace(psi=0.7)
    n = 1000
    trim = float(params.theta_hover * params.act_a0 / params.act_b0)
    xf, xs = _fly3(x0, (np.full(n, trim), np.zeros(n), np.zeros(n), np.zeros(n)), params, 0.01)
    dev = max(float(jnp.max(jnp.abs(jnp.append(a, b) - c))) for a, b, c in zip(xs, xf, x0))
    assert dev <= 1e-12, dev


def _rhs(params):
    f = jax.jit(lambda s, u: jnp.stack(je.helicopter3d_dynamics(H(*s), je.Sticks3D(*u), params)))
    return lambda s, u: np.asarray(f(jnp.asarray(s), jnp.asarray(u)))


def _sticks4(n, dt):
    t = np.arange(n) * dt
    return np.stack([0.11 + 0.02 * np.sin(2.0 * t), 0.01 * np.cos(1.5 * t),
                     -0.008 * np.sin(1.1 * t + 0.3), 0.02 * np.cos(0.8 * t)], -1)


def _x0(params):
    return je.helicopter3d_init(80.0, 0.2, -0.1, params)._replace(vx=1.0, vy=-0.5, q=0.05)


def _rk4(x0, us, params, dt):
    xf, _ = _fly3(x0, tuple(np.asarray(us).T), params, dt)
    return np.array([float(v) for v in xf])


def _scipy(x0, us, params, dt):
    f = _rhs(params)
    x = np.array([float(v) for v in x0])
    for u in np.asarray(us):
        x = solve_ivp(lambda t, s: f(s, u), (0.0, dt), x, method="DOP853", rtol=1e-12,
                      atol=1e-12).y[:, -1]
    return x


def test_open_loop_matches_solve_ivp(x64, params):
    """All four sticks, default k_qz, 2 s at the default dt: RK4 within 2e-5 relative of
    solve_ivp (the actuator's omega dt = 0.15 sets the error, as in the planar test)."""
    us = _sticks4(200, 0.01)
    np.testing.assert_allclose(_rk4(_x0(params), us, params, 0.01),
                               _scipy(_x0(params), us, params, 0.01), rtol=2e-5, atol=1e-7)


def test_fourth_order_convergence(x64, params):
    """Global error over 2 s against solve_ivp (rtol 1e-12), sticks held on a 0.1 s grid:
    halving dt divides it by ~16 (order > 3.7; measured ratios 15, 16)."""
    coarse = _sticks4(20, 0.1)
    ref = _scipy(_x0(params), coarse, params, 0.1)
    errs = [np.max(np.abs(_rk4(_x0(params), np.repeat(coarse, m, 0), params, 0.1 / m) - ref))
            for m in (2, 4, 8)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.7), (errs, orders)


@pytest.mark.parametrize("angle, axis, sign", [("phi", 1, +1), ("theta", 0, -1)])
def test_positive_roll_thrusts_toward_plus_y_and_pitch_toward_minus_x(x64, params, angle, axis,
                                                                      sign):
    """At hover collective and 0.1 rad of roll (pitch), at rest: the acceleration is
    (Gamma/m_h) sin(0.1) = g_h sin(0.1) toward +y (toward -x)."""
    x = je.helicopter3d_init(50.0, 0.0, 0.0, params)._replace(**{angle: 0.1})
    d = je.helicopter3d_dynamics(x, (0.0, 0.0, 0.0, 0.0), params)
    acc = np.array([float(d.vx), float(d.vy), float(d.vz)])
    ref = np.array([0.0, 0.0, 9.81 * (1 - np.cos(0.1))])
    ref[axis] = sign * 9.81 * np.sin(0.1)
    np.testing.assert_allclose(acc, ref, atol=1e-12)


def test_positive_cyclic_sticks_roll_right_and_pitch_nose_up(x64, params):
    """Trim collective, 0.5 s of +0.01 rad roll (pitch) cyclic: roll (pitch) grows positive and
    the helicopter drifts toward +y (toward -x)."""
    n = 300
    trim = np.full(n, float(params.theta_hover))
    pulse = np.where(np.arange(n) < 50, 0.01, 0.0)
    zero = np.zeros(n)
    xr, _ = _fly3(je.helicopter3d_init(50.0, 0.0, 0.0, params), (trim, pulse, zero, zero),
                  params, 0.01)
    xp, _ = _fly3(je.helicopter3d_init(50.0, 0.0, 0.0, params), (trim, zero, pulse, zero),
                  params, 0.01)
    assert float(xr.phi) > 0.01 and float(xr.y) > 0.05 and abs(float(xr.x)) < 1e-12
    assert float(xp.theta) > 0.01 and float(xp.x) < -0.05 and abs(float(xp.y)) < 1e-12


def _fd_jacobians(params, x0, u0, eps=1e-6):
    """Central differences of the vector field (NumPy, no autodiff)."""
    f = _rhs(params)
    x0, u0 = np.asarray(x0, float), np.asarray(u0, float)
    A = np.stack([(f(x0 + eps * e, u0) - f(x0 - eps * e, u0)) / (2 * eps) for e in np.eye(14)], 1)
    B = np.stack([(f(x0, u0 + eps * e) - f(x0, u0 - eps * e)) / (2 * eps) for e in np.eye(4)], 1)
    return A, B


def test_pitch_and_yaw_transfer_functions_are_the_hover_linearisation(x64, params):
    """C (sI - A)^-1 B of a finite-difference linearisation at hover (heading 0.4 rad) equals
    transfer_functions' "pitch" k14/(s (s + k15)) and "yaw" k16/(s (s + k17)) (and the planar
    "height", altitude = -z, and "roll") to 1e-9 relative (central differences of a field
    linear in these channels near hover: measured 1e-11)."""
    x0 = je.helicopter3d_init(100.0, 0.0, 0.0, params)._replace(psi=0.4)
    u0 = (float(params.theta_hover * params.act_a0 / params.act_b0), 0.0, 0.0, 0.0)
    A, B = _fd_jacobians(params, [float(v) for v in x0], u0)
    tf = je.transfer_functions(params)
    np.testing.assert_allclose(np.asarray(tf["pitch"][0]), [64.0])
    np.testing.assert_allclose(np.asarray(tf["pitch"][1]), [1.0, 6.0, 0.0])
    np.testing.assert_allclose(np.asarray(tf["yaw"][0]), [40.0])
    np.testing.assert_allclose(np.asarray(tf["yaw"][1]), [1.0, 4.0, 0.0])
    idx = {f: i for i, f in enumerate(H._fields)}
    for s in (0.3j, 2.0 + 1.0j, 17.0j, -0.5 + 4j):
        G = np.linalg.solve(s * np.eye(14) - A, B)
        for name, i_u, i_y, sign in (("pitch", 2, "theta", 1), ("yaw", 3, "psi", 1),
                                     ("roll", 1, "phi", 1), ("height", 0, "z", -1)):
            num, den = map(np.asarray, tf[name])
            ref = np.polyval(num, s) / np.polyval(den, s)
            assert sign * G[idx[i_y], i_u] == pytest.approx(ref, rel=1e-9), (name, s)


def test_component_steps_like_the_function(x64, params):
    hc = je.Helicopter3D(dt=0.02)
    x0 = hc.init(40.0, 0.1, -0.05, params)
    u = je.Sticks3D(0.12, 0.01, -0.01, 0.02)
    x1, prev = hc.step(x0, u, params)
    assert prev is x0
    ref = je.helicopter3d_step(x0, u, params, dt=0.02)[0]
    assert all(float(a) == float(b) for a, b in zip(x1, ref))
    assert float(x0.z) == -40.0 and float(x0.theta0) == pytest.approx(float(params.theta_hover))


def test_batches_and_differentiates(params):
    """float32 default: vmap over a batch of start heights, grad of the final pitch with
    respect to k14 (positive: more cyclic effectiveness, more pitch), against a central
    difference to 1e-2 relative (float32)."""
    n = 50
    sticks = (jnp.full(n, params.theta_hover), jnp.zeros(n), jnp.full(n, 0.01), jnp.zeros(n))

    def final_pitch(k14, h0):
        p = params.replace(k14=k14)
        return _fly3(je.helicopter3d_init(h0, 0.0, 0.0, p), sticks, p, 0.01)[0].theta

    th = jax.vmap(lambda h: final_pitch(64.0, h))(jnp.array([30.0, 60.0, 90.0]))
    assert th.shape == (3,) and float(jnp.ptp(th)) == 0.0 and float(th[0]) > 0
    vg = jax.jit(jax.value_and_grad(final_pitch))    # the gradient and the values, one program
    g = float(vg(64.0, 50.0)[1])
    fd = (float(vg(65.0, 50.0)[0]) - float(vg(63.0, 50.0)[0])) / 2.0
    assert g > 0 and g == pytest.approx(fd, rel=1e-2)
