import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from _plant import collective_reference_of_motion


def _inputs(**kw):
    base = dict(coll_ref=0.1, roll_ref=-0.003, f1=1700.0, f2=1680.0, d2z_s=0.4, h_s=120.0,
                phi_s=0.2, h_h=119.0, phi_h=0.19)
    base.update(kw)
    return je.EmulatorInput(**{k: jnp.asarray(v) for k, v in base.items()})


def _run(mode, gains, inputs_seq, params, saturate=False, dt=0.01):
    step = lambda s, u: je.emulator_step(s, u, gains, params, dt=dt, mode=mode, saturate=saturate)
    s0 = (je.emulator_init(), je.make_law(mode, gains).init(params, params))
    return jax.lax.scan(step, s0, inputs_seq)


def test_pure_inversion_passes_the_reference_through(params):
    inp = _inputs()
    _, out = je.emulator_step(je.emulator_init(), inp, je.default_gains("paper"), params,
                              dt=0.01, saturate=False)
    assert float(out.coll) == pytest.approx(0.1, abs=1e-7)
    assert float(out.roll) == pytest.approx(-0.003, abs=1e-8)


def test_emulator_scalings_eq10(params):
    inp = _inputs()
    _, out = je.emulator_step(je.emulator_init(), inp, je.default_gains("paper"), params, dt=0.01)
    assert float(out.coll_emu) == pytest.approx(float(params.theta_hover / (350 * 9.81)) * 3380, rel=1e-6)
    _, lit = je.emulator_step(je.emulator_init(), inp, je.default_gains("paper"), params, dt=0.01,
                              mode="literal")
    assert float(lit.coll_emu) == pytest.approx(3380.0)


@pytest.mark.parametrize("u, dt", [(20.0, 0.01), (-3.0, 0.05)])
def test_double_integral_is_exact_for_held_thrust(x64, params, u, dt):
    n = 50
    seq = jax.tree_util.tree_map(lambda a: jnp.full((n,), a), _inputs(f1=100.0 + u, f2=100.0))
    s, out = _run("paper", je.default_gains("paper"), seq, params, dt=dt)
    T = n * dt
    assert float(s[0].i1) == pytest.approx(u * T, rel=1e-12)
    assert float(s[0].i2) == pytest.approx(u * T**2 / 2, rel=1e-12)
    # sticks at step k see only the thrusts of steps 0..k-1 (docs/model.md section 6)
    k = np.arange(n)
    np.testing.assert_allclose(out.roll_emu, params.arm / params.ixx_s * u * (k * dt) ** 2 / 2,
                               rtol=1e-12, atol=1e-15)


def test_discrete_pid_eq11_no_derivative_kick(x64, params):
    g = je.Gains(2.0, 0.5, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    e = np.array([1.0, 1.5, 0.5, 0.0])
    h_s = 100.0 + e
    seq = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (4,)),
                                 _inputs(h_s=jnp.asarray(h_s), h_h=100.0))
    _, out = _run("feedback", g, seq, params)
    dt = 0.01
    de = np.diff(e, prepend=e[0])
    I = np.cumsum(e) * dt
    pid = 2.0 * e + 0.5 * de / dt + 3.0 * I
    np.testing.assert_allclose(np.asarray(out.coll) - np.asarray(out.coll_newref), pid, rtol=1e-12)


def test_eq15_eq16_new_references(params):
    g = je.Gains(1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.01, 0.5)
    _, out = je.emulator_step(je.emulator_init(), _inputs(), g, params, dt=0.01, saturate=False)
    assert float(out.coll_newref) == pytest.approx(0.1 + 0.01 * 0.4)
    assert float(out.roll_newref) == pytest.approx(-0.003 + 0.5 * 0.2)
    assert float(out.coll) == pytest.approx(float(out.coll_newref), abs=1e-7)


@pytest.mark.parametrize("mode", je.MODES)
def test_stick_saturation(params, mode):
    g = je.Gains(50.0, 0.0, 0.0, 50.0, 0.0, 0.0, 0.0, 0.0)
    _, out = je.emulator_step(je.emulator_init(), _inputs(coll_ref=5.0, roll_ref=5.0), g, params,
                              dt=0.01, mode=mode)
    # literal: 5 - (F1 + F2) < 0 hits the lower collective limit
    assert float(out.coll) == pytest.approx(-0.218 if mode == "literal" else 0.314)
    assert float(out.roll) == pytest.approx(0.14)
    assert bool(out.saturated)
    _, free = je.emulator_step(je.emulator_init(), _inputs(coll_ref=5.0, roll_ref=5.0), g, params,
                               dt=0.01, mode=mode, saturate=False)
    assert abs(float(free.coll)) > 0.314 and not bool(free.saturated)


def test_stick_laws_differ_as_spec_says(params):
    g = je.Gains(0.3, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0)
    inp = _inputs()
    outs = {m: je.emulator_step(je.emulator_init(), inp, g, params, dt=0.01, mode=m,
                                saturate=False)[1] for m in je.MODES}
    p = outs["paper"]
    assert float(p.coll) == pytest.approx(float(p.coll_emu + 0.3 * (p.coll_newref - p.coll_emu)), rel=1e-5)
    lit = outs["literal"]
    assert float(lit.coll) == pytest.approx(0.3 * (0.1 - 3380.0), rel=1e-5)
    fb = outs["feedback"]
    assert float(fb.coll) == pytest.approx(0.1 + 0.3 * (120.0 - 119.0), rel=1e-5)
    assert float(fb.roll) == pytest.approx(-0.003 + 0.2 * 0.01, rel=1e-4)


@pytest.mark.parametrize("inversion", je.INVERSIONS)
def test_reference_sticks_invert_the_models(x64, params, inversion):
    tr = je.paper_trial(2)
    t = jnp.linspace(0.0, 9.9, 100)
    coll, roll = je.reference_sticks(tr, t, params, inversion)
    # theta_ref derivatives by finite differences of theta_reference
    th = lambda s: je.theta_reference(tr, s, params, inversion)
    eps = 1e-4
    d1 = (th(t + eps) - th(t - eps)) / (2 * eps)
    d2 = (th(t + eps) - 2 * th(t) + th(t - eps)) / eps**2
    expect = (d2 + 21 * d1 + 225 * th(t)) / 225
    np.testing.assert_allclose(coll, expect, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(roll, (0.0 + 8 * (-np.pi / 50)) / 86, rtol=1e-12)
    if inversion == "coupled":
        # Eq. 7 thrust at theta_ref balances the desired acceleration with the roll coupling
        hd, rd = tr.height(t), tr.roll(t)
        gamma = je.rotor_thrust(th(t), params)
        # the helicopter's dv/dt (phi = phi_d, v = dh_d) equals the desired d2h_d
        dv = gamma * jnp.cos(rd.phi) / params.m_h - params.g_h + params.z_w * hd.dh
        np.testing.assert_allclose(dv, hd.d2h, rtol=1e-9, atol=1e-9)


def test_coupled_equals_linear_at_zero_roll(x64, params):
    tr = je.landing_trajectory(-120.0, 0.0, 9.0)
    t = jnp.linspace(0, 9, 50)
    a = je.reference_sticks(tr, t, params, "linear")
    b = je.reference_sticks(tr, t, params, "coupled")
    np.testing.assert_allclose(a[0], b[0], rtol=1e-12)


@pytest.mark.parametrize("call, match", [
    (lambda p: je.default_gains("papr"), "mode must be one of"),
    (lambda p: je.reference_sticks(je.paper_trial(1), 0.0, p, "cubic"), "inversion must be one of"),
    (lambda p: je.emulator_step(je.emulator_init(), _inputs(), je.default_gains(), p, dt=0.01,
                                mode="x"), "mode must be one of"),
])
def test_bad_static_options(params, call, match):
    with pytest.raises(ValueError, match=match):
        call(params)


@pytest.mark.parametrize("t0", [0.0, 0.7, 3.0])
def test_spacecraft_reference_uses_exact_derivatives_of_its_motion(x64, params, t0):
    """reference="spacecraft": the Lie derivatives by nested jvp equal the derivatives of the
    continuous closed-loop spacecraft motion (solve_ivp, rtol 1e-12, then a polynomial fit)."""
    from scipy.integrate import solve_ivp
    tr = je.paper_trial(1)
    ctrl = je.trajectory_controller(tr)

    def rhs(t, x):
        s = je.SpacecraftState(*x)
        f = je.spacecraft_dynamics(s, ctrl(t, s, params), params)
        return np.array([float(v) for v in f])

    x0 = np.array([float(v) for v in je.spacecraft_init(tr, params)])
    sol = solve_ivp(rhs, (0.0, 3.2), x0, method="DOP853", rtol=1e-13, atol=1e-13,
                    dense_output=True)
    lo = max(t0 - 0.1, 0.0)
    tau = np.linspace(lo, lo + 0.2, 81)
    expect = collective_reference_of_motion(tau, sol.sol(tau)[0], t0, params)
    xs = je.SpacecraftState(*sol.sol(t0))
    coll, roll = je.spacecraft_reference_sticks(xs, t0, params, ctrl, params, "linear")
    assert float(coll) == pytest.approx(float(expect), rel=1e-6, abs=1e-7)
    fx = rhs(t0, sol.sol(t0))
    assert float(roll) == pytest.approx((fx[3] + 8 * fx[2]) / 86, rel=1e-9)


def test_bad_reference_option(params):
    with pytest.raises(ValueError, match="reference must be one of"):
        je.simulate(je.paper_trial(1), je.default_gains(), params, reference="truth")
