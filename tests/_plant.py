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
