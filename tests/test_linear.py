"""Linearisation by autodiff against finite differences, the model's Eq. 8/9 transfer functions,
scipy's ZOH discretisation and the simulator's own RK4 step."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal

import jaxemu as je
from jaxemu.analysis.linear import linearize, step_jacobians, to_control, to_scipy, zoh

ROLLED = je.HelicopterState(40.0, -2.0, 0.4, 0.1, 0.12, 0.3, 5.0, 1.5)


def _fd_jacobians(f, cls, x, u, params, h=1e-6):
    xv, uv = np.array([float(v) for v in x]), np.array([float(v) for v in u])
    g = lambda a, b: np.array([float(v) for v in f(cls(*a), tuple(b), params)])
    A = np.stack([(g(xv + h * e, uv) - g(xv - h * e, uv)) / (2 * h) for e in np.eye(len(xv))], 1)
    B = np.stack([(g(xv, uv + h * e) - g(xv, uv - h * e)) / (2 * h) for e in np.eye(len(uv))], 1)
    return A, B


@pytest.mark.parametrize("plant, x, u", [
    ("helicopter", None, None), ("helicopter", ROLLED, (0.1, -0.02)),
    ("spacecraft", None, None), ("spacecraft", je.SpacecraftState(50.0, -3.0, 0.3, 0.2, 1.0, 2.0),
                                 (1800.0, 1500.0))])
def test_jacobians_match_central_differences(x64, params, plant, x, u):
    m = linearize(plant, params, x, u)
    f, cls = (je.helicopter_dynamics, je.HelicopterState) if plant == "helicopter" else \
        (je.spacecraft_dynamics, je.SpacecraftState)
    A, B = _fd_jacobians(f, cls, m.x, m.u, params)
    np.testing.assert_allclose(m.A, A, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(m.B, B, rtol=1e-6, atol=1e-7)


def test_hover_linearisation_is_eq8_and_eq9(x64, params):
    """C (sI - A)^-1 B of the hover linearisation equals transfer_functions(params)."""
    m = linearize("helicopter", params)
    tf = je.transfer_functions(params)
    A, B = np.asarray(m.A), np.asarray(m.B)
    for s in (0.3j, 2.0 + 1.0j, 17.0j, -0.5 + 4j):
        G = np.linalg.solve(s * np.eye(8) - A, B)
        for name, i_u, i_y in (("height", 0, 0), ("roll", 1, 2)):
            num, den = map(np.asarray, tf[name])
            assert G[i_y, i_u] == pytest.approx(np.polyval(num, s) / np.polyval(den, s),
                                                rel=1e-10)
    # hover is a trim point
    x0, u0 = je.analysis.linear.hover_trim("helicopter", params)
    dx = je.helicopter_dynamics(x0, u0, params)
    assert max(abs(float(v)) for v in dx) < 1e-12


def test_zoh_matches_scipy_and_the_rk4_step(x64, params):
    m = linearize("helicopter", params, ROLLED, (0.1, -0.02), dt=0.01)
    ad, bd, *_ = scipy.signal.cont2discrete((np.asarray(m.A), np.asarray(m.B), np.asarray(m.C),
                                            np.asarray(m.D)), 0.01, method="zoh")
    np.testing.assert_allclose(m.Ad, ad, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(m.Bd, bd, rtol=1e-11, atol=1e-13)
    # at the trim point (an equilibrium) the RK4 step's Jacobians are RK4 applied to the
    # linear field: the 4th-order Taylor polynomial of expm(A dt), O((|A| dt)^5) off
    h = linearize("helicopter", params, dt=0.01)
    Phi, Gam = step_jacobians("helicopter", params, dt=0.01)
    assert np.max(np.abs(np.asarray(Phi) - np.asarray(h.Ad))) < 1e-5
    assert np.max(np.abs(np.asarray(Gam) - np.asarray(h.Bd))) < 1e-5
    assert np.max(np.abs(np.asarray(Phi) - np.asarray(h.Ad))) > 1e-12     # but not exactly


def test_hand_over_to_scipy_and_python_control(x64, params):
    control = pytest.importorskip("control")
    m = linearize("helicopter", params, outputs=("h",))
    ss = to_scipy(m)
    d = to_scipy(m, discrete=True)
    assert isinstance(ss, scipy.signal.StateSpace) and d.dt == 0.01
    c = to_control(m)
    cd = to_control(m, discrete=True)
    assert c.dt == 0 and cd.dt == 0.01 and list(c.input_labels) == ["coll", "roll"]
    w = np.array([0.5, 3.0])
    resp = c.frequency_response(w)
    G = np.linalg.solve(1j * 3.0 * np.eye(8) - np.asarray(m.A), np.asarray(m.B))[0, 0]
    assert complex(resp.complex[0, 0, 1]) == pytest.approx(G, rel=1e-10)


def test_linearize_is_traceable(params):
    f = jax.jit(jax.vmap(lambda phi: linearize(
        "helicopter", params, ROLLED._replace(phi=phi), (0.1, 0.0)).A[1, 4]))
    vals = f(jnp.array([0.0, 0.5]))
    # d(dv/dt)/d(theta0) = k_nl c^3 / 3 cos(phi) / m_h: the heave gain scales with cos(phi)
    assert float(vals[1] / vals[0]) == pytest.approx(np.cos(0.5), rel=1e-6)


def test_bad_arguments(params):
    with pytest.raises(ValueError, match="plant must be one of"):
        linearize("rocket", params)
    with pytest.raises(ValueError, match="unknown outputs"):
        linearize("helicopter", params, outputs=("altitude",))
