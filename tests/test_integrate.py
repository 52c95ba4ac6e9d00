import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import jaxemu as je


def _linear(x, u, A):
    return A @ x + u


@pytest.mark.parametrize("dt", [0.1, 0.01])
def test_rk4_step_matches_matrix_exponential(x64, dt):
    A = jnp.array([[0.0, 1.0], [-4.0, -0.4]])
    x = jnp.array([1.0, 0.0])
    u = jnp.array([0.0, 0.3])
    got = je.rk4_step(_linear, x, u, A, dt)
    # exact: x(dt) = e^{A dt} x + A^{-1}(e^{A dt} - I) u
    E = scipy.linalg.expm(np.asarray(A) * dt)
    exact = E @ np.asarray(x) + np.linalg.solve(np.asarray(A), (E - np.eye(2)) @ np.asarray(u))
    # RK4 is exact up to the 4th-order Taylor term: local error ~ |A dt|^5 / 120.
    assert np.max(np.abs(np.asarray(got) - exact)) < 5 * (2.0 * dt) ** 5 / 120


def test_rk4_on_pytrees(x64):
    f = lambda x, u, p: {"a": x["b"], "b": -p * x["a"] + u}
    x = je.rk4_step(f, {"a": 1.0, "b": 0.0}, 0.0, 1.0, 0.01)
    assert abs(float(x["a"]) - np.cos(0.01)) < 1e-12 and abs(float(x["b"]) + np.sin(0.01)) < 1e-10
