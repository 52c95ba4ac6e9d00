import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from _plant import hold, rk4_rollout, scipy_rollout


def _thrust_profile(n, dt):
    t = np.arange(n) * dt
    base = 350 * 9.81 / 2
    return np.stack([base * (1 + 0.2 * np.sin(1.3 * t)), base * (1 + 0.15 * np.cos(0.7 * t))], -1)


def _x0():
    return je.SpacecraftState(150.0, 0.0, 0.3, 0.0, 0.0, 0.0)


def test_open_loop_matches_solve_ivp(x64, params):
    dt, n = 0.05, 60
    us = _thrust_profile(n, dt)
    got = rk4_rollout(je.spacecraft_dynamics, _x0(), us, params, dt)
    ref = scipy_rollout(je.spacecraft_dynamics, _x0(), us, params, dt)
    np.testing.assert_allclose(got, ref, rtol=1e-7, atol=1e-7)


def test_fourth_order_convergence(x64, params):
    coarse = _thrust_profile(20, 0.2)   # input held over 0.2 s intervals
    ref = scipy_rollout(je.spacecraft_dynamics, _x0(), coarse, params, 0.2)
    errs = []
    for m in (2, 4, 8):
        x = rk4_rollout(je.spacecraft_dynamics, _x0(), hold(coarse, m), params, 0.2 / m)
        errs.append(np.max(np.abs(x - ref)))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.7), (errs, orders)


def test_mixing_inverts_eq5(params):
    f1, f2 = je.wrench_to_thrust(3000.0, 120.0, params)
    Z, L = je.thrust_to_wrench(f1, f2, params)
    assert float(Z) == pytest.approx(3000.0) and float(L) == pytest.approx(120.0)


def test_controller_holds_hover_and_clips(params):
    tr = je.landing_trajectory(-100.0, 0.0, 10.0, zf=-100.0)   # hover: zero motion
    ctrl = je.trajectory_controller(tr)
    x = je.spacecraft_init(tr, params)
    f1, f2 = ctrl(0.0, x, params)
    assert float(f1 + f2) == pytest.approx(350 * 9.81, rel=1e-6) and float(f1 - f2) == pytest.approx(0.0)
    pm = je.mars_params(f_max=500.0)
    x2, out = je.spacecraft_step(x, 0.0, pm, dt=0.01, controller=ctrl)
    assert float(out.f1) == 500.0 and float(out.f2) == 500.0


def test_eq15_acceleration_is_dw_dt_times_cos(x64, params):
    x = je.SpacecraftState(100.0, -3.0, 0.4, 0.1, 0.0, 0.0)
    f1, f2 = 1800.0, 1500.0
    dw = je.spacecraft_dynamics(x, (f1, f2), params).w
    assert float(je.spacecraft_acceleration_z(x, f1, f2, params)) == pytest.approx(
        -float(dw) * np.cos(0.4), rel=1e-12)


def test_step_is_scannable_and_vmappable(params):
    tr = je.paper_trial(1)
    ctrl = je.trajectory_controller(tr)
    step = lambda x, t: je.spacecraft_step(x, t, params, dt=0.01, controller=ctrl)
    x, out = jax.lax.scan(step, je.spacecraft_init(tr, params), jnp.arange(1000) * 0.01)
    assert out.f1.shape == (1000,) and abs(float(x.h)) < 2.0   # lands near h = 0
    xb = jax.vmap(lambda h: je.SpacecraftState(h, 0.0, 0.0, 0.0, 0.0, 0.0))(jnp.array([10.0, 20.0]))
    xn, _ = jax.vmap(lambda s: step(s, 0.0))(xb)
    assert xn.h.shape == (2,)
