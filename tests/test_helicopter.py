import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal

import jaxemu as je
from _plant import hold, rk4_rollout, scipy_rollout


def _fly(sticks, params, dt, phi0=0.0):
    """Helicopter from hover at 100 m on recorded sticks; states at every step."""
    x0 = je.helicopter_init(100.0, phi0, params)
    step = lambda x, u: je.helicopter_step(x, u, params, dt=dt)
    _, xs = jax.lax.scan(step, x0, je.Sticks(*map(jnp.asarray, sticks)))
    return xs


def _doublet(t, amp, t0=0.5, width=1.0):
    return amp * (((t >= t0) & (t < t0 + width)).astype(float)
                  - ((t >= t0 + width) & (t < t0 + 2 * width)).astype(float))


def test_transfer_functions_from_params(params):
    tf = je.transfer_functions(params)
    num, den = map(np.asarray, tf["height"])
    np.testing.assert_allclose(num, [225 * 117.0], rtol=1e-6)
    np.testing.assert_allclose(den, np.convolve([1, 21, 225], [1, 0.68, 0]), rtol=1e-6)
    rnum, rden = map(np.asarray, tf["roll"])
    np.testing.assert_allclose(rnum, [86.0])
    np.testing.assert_allclose(rden, [1, 8, 0])
    # derived, not constants: a thinner atmosphere lowers the height gain
    num2, _ = je.transfer_functions(params.replace(c_atm=55.0))["height"]
    assert float(num2[0]) < float(num[0])


@pytest.mark.parametrize("channel, amp", [("height", 0.002), ("height", -0.004), ("roll", 0.002)])
def test_nonlinear_response_matches_linear_model(x64, params, channel, amp):
    dt, n = 0.01, 600
    t = np.arange(n) * dt
    d = _doublet(t, amp)
    trim = float(params.theta_hover * params.act_a0 / params.act_b0)
    if channel == "height":
        xs = _fly((trim + d, np.zeros(n)), params, dt)
        y = np.asarray(xs.h) - 100.0
    else:
        xs = _fly((trim + np.zeros(n), d), params, dt)
        y = np.asarray(xs.phi)
    num, den = map(np.asarray, je.transfer_functions(params)[channel])
    # scipy's zero-order-hold simulation of the linear transfer function
    _, y_lin, _ = scipy.signal.lsim((num, den), d, t, interp=False)
    # xs[k] is the state at t_k, before input k acts; lsim's y[k] likewise
    peak = np.max(np.abs(y_lin))
    assert np.max(np.abs(y - y_lin)) <= 0.01 * peak, np.max(np.abs(y - y_lin)) / peak


def test_roll_heave_coupling_is_what_the_linear_model_misses(x64, params):
    """Hover collective at 20 deg of roll loses height: cos(phi) in dv/dt."""
    trim = float(params.theta_hover)
    xs = _fly((np.full(200, trim), np.zeros(200)), params, 0.01, phi0=0.35)
    a, zw, t = 9.81 * (np.cos(0.35) - 1.0), -0.68, 1.99   # dv/dt = a + z_w v, closed form:
    h = 100.0 - a / zw * (t - (np.exp(zw * t) - 1.0) / zw)
    assert float(xs.h[-1]) == pytest.approx(h, abs=1e-8) and h < 99.5
    xs0 = _fly((np.full(200, trim), np.zeros(200)), params, 0.01)
    assert abs(float(xs0.h[-1]) - 100.0) < 1e-9


def _x0(params):
    return je.helicopter_init(80.0, 0.2, params)


def _sticks(n, dt):
    t = np.arange(n) * dt
    return np.stack([0.11 + 0.02 * np.sin(2.0 * t), 0.01 * np.cos(1.5 * t)], -1)


def test_open_loop_matches_solve_ivp(x64, params):
    # The default dt: the actuator (omega 15 rad/s) makes omega dt = 0.15, so RK4's global
    # error is ~1e-6 of each state's scale (measured: 4.7e-6 on dtheta0).
    dt, n = 0.01, 200
    us = _sticks(n, dt)
    got = rk4_rollout(je.helicopter_dynamics, _x0(params), us, params, dt)
    ref = scipy_rollout(je.helicopter_dynamics, _x0(params), us, params, dt)
    np.testing.assert_allclose(got, ref, rtol=2e-5, atol=1e-7)


def test_fourth_order_convergence(x64, params):
    coarse = _sticks(20, 0.1)
    ref = scipy_rollout(je.helicopter_dynamics, _x0(params), coarse, params, 0.1)
    errs = [np.max(np.abs(rk4_rollout(je.helicopter_dynamics, _x0(params), hold(coarse, m),
                                      params, 0.1 / m) - ref)) for m in (2, 4, 8)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.7), (errs, orders)


def test_hover_initial_state(params):
    x = je.helicopter_init(50.0, 0.1, params)
    assert float(x.theta0) == pytest.approx(float(params.theta_hover))
    assert float(je.rotor_thrust(x.theta0, params)) == pytest.approx(15 * 9.81, rel=1e-5)
