"""jaxemu.core.linsolve.solve against numpy.linalg.solve (LAPACK), its gradient against finite
differences and jnp.linalg.solve's, and jit(vmap(grad)) composition."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxemu.core.linsolve import solve


@pytest.mark.parametrize("n", [1, 2, 3, 4, 8])
@pytest.mark.parametrize("kind", ["real", "complex", "needs-pivoting"])
def test_matches_numpy(x64, n, kind):
    rng = np.random.default_rng(n)
    M = rng.normal(size=(7, n, n))
    if kind == "complex":
        M = M + 1j * rng.normal(size=(7, n, n))
    if kind == "needs-pivoting":       # zero leading pivots: without row swaps this fails
        M[:, np.arange(n), np.arange(n)] = 0.0
        M = M + np.eye(n)[::-1] * 5
    b = rng.normal(size=n)
    ref = np.linalg.solve(M, np.broadcast_to(b, (7, n))[..., None])[..., 0]
    np.testing.assert_allclose(np.asarray(solve(M, b)), ref, rtol=1e-10, atol=1e-10)
    B = rng.normal(size=(7, n, 3))          # several right-hand sides
    np.testing.assert_allclose(np.asarray(solve(M, B)), np.linalg.solve(M, B), rtol=1e-10,
                               atol=1e-10)


def test_broadcasts_one_matrix_against_many_right_hand_sides(x64):
    rng = np.random.default_rng(0)
    M, b = rng.normal(size=(4, 4)) + 4 * np.eye(4), rng.normal(size=(5, 4, 1))
    np.testing.assert_allclose(np.asarray(solve(M, b))[..., 0], np.linalg.solve(M, b[..., 0].T).T,
                               rtol=1e-12)


def test_unit_circle_resolvent_in_float32_is_as_accurate_as_lapack():
    """The use in the margins: (zI - A)^-1 B with |z| = 1 down to w dt = 1e-6 and A with an
    eigenvalue at exactly 1 (an integrator): float32 elimination within 4x complex64 LAPACK's
    error (the error is the rounding of z and A to complex64, not the solver)."""
    rng = np.random.default_rng(1)
    A = np.diag([1.0, 0.995, 0.5, -0.3])
    A[0, 1:] = 0.05 * rng.normal(size=3)            # upper triangular: eigenvalue 1 stays
    A[1:, 1:] += 0.02 * rng.normal(size=(3, 3))
    z = np.exp(1j * np.geomspace(1e-6, np.pi, 256))
    M = z[:, None, None] * np.eye(4) - A
    ref = np.linalg.solve(M, np.ones((256, 4, 1)))[..., 0]
    M32 = jnp.asarray(M, jnp.complex64)
    got = np.asarray(solve(M32, jnp.ones(4, jnp.float32)))
    lap = np.asarray(jnp.linalg.solve(M32, jnp.ones((256, 4, 1), jnp.float32)))[..., 0]
    err = np.abs(got - ref) / np.abs(ref).max(axis=-1, keepdims=True)
    err_lapack = np.abs(lap - ref) / np.abs(ref).max(axis=-1, keepdims=True)
    assert np.all(err <= 4 * err_lapack + 1e-6), (err.max(), err_lapack.max())


def test_complex_gradient_matches_jnp_linalg(x64):
    rng = np.random.default_rng(4)
    M = rng.normal(size=(3, 4, 4)) + 1j * rng.normal(size=(3, 4, 4))
    M[:, 0, 0] = 0.0                                  # the first pivot is a row swap
    b = rng.normal(size=(4, 1))
    f = lambda M: jnp.sum(jnp.abs(solve(M, b)) ** 2)
    g = lambda M: jnp.sum(jnp.abs(jnp.linalg.solve(M, jnp.broadcast_to(b, (3, 4, 1)))) ** 2)
    np.testing.assert_allclose(jax.grad(f)(M), jax.grad(g)(M), rtol=1e-9)


def test_integer_input_is_solved_in_floating_point():
    x = solve(np.array([[2, 1], [1, 3]]), np.array([1, 2]))
    np.testing.assert_allclose(np.asarray(x), [0.2, 0.6], rtol=1e-6)


def test_gradient_matches_jnp_linalg_and_finite_differences(x64):
    rng = np.random.default_rng(2)
    M, b = rng.normal(size=(5, 5)) + 3 * np.eye(5), rng.normal(size=5)
    f = lambda M, b: jnp.sum(jnp.sin(solve(M, b)))
    g = lambda M, b: jnp.sum(jnp.sin(jnp.linalg.solve(M, b)))
    for i in (0, 1):
        np.testing.assert_allclose(jax.grad(f, i)(M, b), jax.grad(g, i)(M, b), rtol=1e-9)
    E = rng.normal(size=(5, 5))
    h = 1e-6
    fd = (f(M + h * E, b) - f(M - h * E, b)) / (2 * h)
    assert float(jnp.sum(jax.grad(f)(M, b) * E)) == pytest.approx(float(fd), rel=1e-6)


def test_jit_vmap_grad_composes(x64):
    rng = np.random.default_rng(3)
    Ms, bs = rng.normal(size=(6, 3, 3)) + 3 * np.eye(3), rng.normal(size=(6, 3))
    f = jax.jit(jax.vmap(jax.grad(lambda M, b: jnp.sum(solve(M, b) ** 2))))
    ref = jax.vmap(jax.grad(lambda M, b: jnp.sum(jnp.linalg.solve(M, b) ** 2)))(Ms, bs)
    np.testing.assert_allclose(f(Ms, bs), ref, rtol=1e-9)


def test_no_lapack_call_in_the_compiled_program():
    hlo = jax.jit(solve).lower(jnp.eye(3) * 2, jnp.ones(3)).as_text()
    assert "custom_call" not in hlo and "lapack" not in hlo.lower()


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="n, n"):
        solve(jnp.ones((3, 2)), jnp.ones(3))
    with pytest.raises(ValueError, match="rows"):
        solve(jnp.eye(3), jnp.ones(4))
    with pytest.raises(ValueError, match="n, n"):
        solve(jnp.ones(3), jnp.ones(3))
    with pytest.raises(ValueError, match="b must be"):
        solve(jnp.eye(3), jnp.float32(1.0))
