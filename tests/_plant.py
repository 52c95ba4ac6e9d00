"""Helpers shared by the plant tests: open-loop RK4 rollouts and a SciPy reference."""
import jax
import numpy as np
from scipy.integrate import solve_ivp

import jaxemu as je


def rk4_rollout(f, x0, us, params, dt):
    """Final state after len(us) RK4 steps of f with inputs us[k] held (zero-order hold)."""
    def body(x, u):
        return je.rk4_step(f, x, (u[0], u[1]), params, dt), None
    x, _ = jax.lax.scan(body, x0, us)
    return np.array([float(v) for v in x])


def scipy_rollout(f, x0, us, params, dt):
    """The same zero-order-hold input integrated interval by interval with DOP853."""
    cls = type(x0)
    x = np.array([float(v) for v in x0])
    for u in np.asarray(us):
        rhs = lambda t, s, u=u: np.array([float(v) for v in f(cls(*s), (u[0], u[1]), params)])
        x = solve_ivp(rhs, (0.0, dt), x, method="DOP853", rtol=1e-10, atol=1e-12).y[:, -1]
    return x


def hold(coarse, m):
    """Inputs held constant over coarse intervals, resampled for a step m times finer."""
    return np.repeat(np.asarray(coarse), m, axis=0)


def collective_reference_of_motion(tau, h, t0, params):
    """delta_collref of docs/model.md section 5's linear inversion from samples h(tau) of a smooth
    altitude history around t0: derivatives up to the 4th from a degree-9 polynomial fit."""
    poly = np.polynomial.Polynomial.fit(np.asarray(tau) - t0, np.asarray(h), 9)
    dh, d2h, d3h, d4h = (float(poly.deriv(k)(0.0)) for k in (1, 2, 3, 4))
    th = params.theta_hover + (d2h - params.z_w * dh) / params.z_theta
    dth = (d3h - params.z_w * d2h) / params.z_theta
    d2th = (d4h - params.z_w * d3h) / params.z_theta
    return (d2th + params.act_a1 * dth + params.act_a0 * th) / params.act_b0
