"""Z-Y-X Euler attitude of the three-dimensional plants (docs/model.md section 14) against
independent references: scipy's rotations, and dR/dt = R [w]x integrated by solve_ivp."""
import jax
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

import jaxemu as je

ANGLES = [(0.3, -0.4, 1.1), (-1.2, 0.9, -2.5), (0.0, 0.0, 0.0), (2.8, -1.3, 3.0)]


@pytest.mark.parametrize("phi, theta, psi", ANGLES)
def test_rotation_is_scipys_intrinsic_zyx(x64, phi, theta, psi):
    """R = Rz(psi) Ry(theta) Rx(phi): scipy's intrinsic 'ZYX' sequence (psi, theta, phi).
    Tolerance 1e-14: a few roundings of products of sines and cosines."""
    R = np.asarray(je.rotation_matrix(phi, theta, psi))
    ref = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
    np.testing.assert_allclose(R, ref, atol=1e-14)
    np.testing.assert_allclose(np.asarray(je.thrust_axis(phi, theta, psi)), ref[:, 2], atol=1e-14)


def test_rotation_broadcasts_over_a_batch(x64):
    phi, theta, psi = (np.array(v) for v in zip(*ANGLES))
    R = np.asarray(je.rotation_matrix(phi, theta, psi))
    assert R.shape == (len(ANGLES), 3, 3)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", R, R), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-14)
    b3 = np.stack(je.thrust_axis(phi, theta, psi), -1)
    np.testing.assert_allclose(b3, R[:, :, 2], atol=1e-15)


def test_positive_roll_tilts_thrust_to_plus_y_and_pitch_to_minus_x(x64):
    """An upward thrust is -T b3 (section 14)."""
    up = lambda phi, theta: -np.asarray(je.thrust_axis(phi, theta, 0.0))
    fy = up(0.2, 0.0)
    assert fy[1] == pytest.approx(np.sin(0.2), abs=1e-15) and fy[0] == 0.0
    fx = up(0.0, 0.2)
    assert fx[0] == pytest.approx(-np.sin(0.2), abs=1e-15) and abs(fx[1]) < 1e-15
    assert up(0.0, 0.0)[2] == -1.0            # level: straight up (z is down)


def _body_rates(t):
    """A smooth body-rate history [rad/s] exercising all three axes."""
    return np.array([0.4 * np.sin(0.9 * t) + 0.1, 0.3 * np.cos(0.7 * t), -0.5 + 0.2 * np.sin(1.3 * t)])


def _euler_of(R):
    """Z-Y-X Euler angles (phi, theta, psi) of R, |theta| < pi/2 (the textbook extraction)."""
    return np.arctan2(R[2, 1], R[2, 2]), -np.arcsin(R[2, 0]), np.arctan2(R[1, 0], R[0, 0])


def test_euler_rates_against_integrating_dR_dt(x64):
    """Integrate the Euler-angle rates (the library's) and, independently, dR/dt = R [w]x on
    the nine entries of R (solve_ivp, DOP853, rtol 1e-12); the angles extracted from R agree
    with the integrated angles to 1e-9 rad at every sample over 6 s (pitch reaches 1.21 rad,
    short of pi/2, and yaw moves by over 1 rad; yaw is compared modulo 2 pi)."""
    e0 = np.array([0.3, -0.2, 2.9])
    rates = jax.jit(lambda e, w: je.euler_rates(e[0], e[1], w[0], w[1], w[2]))

    def f_euler(t, e):
        return np.asarray(rates(e, _body_rates(t)))

    def f_R(t, rflat):
        p, q, r = _body_rates(t)
        W = np.array([[0.0, -r, q], [r, 0.0, -p], [-q, p, 0.0]])
        return (rflat.reshape(3, 3) @ W).ravel()

    ts = np.linspace(0.0, 6.0, 25)
    kw = dict(t_eval=ts, method="DOP853", rtol=1e-12, atol=1e-13)
    E = solve_ivp(f_euler, (0.0, 6.0), e0, **kw).y
    R0 = Rotation.from_euler("ZYX", e0[::-1]).as_matrix()
    Rs = solve_ivp(f_R, (0.0, 6.0), R0.ravel(), **kw).y
    assert np.max(np.abs(E[1])) < 1.3 and np.ptp(np.unwrap(E[2])) > 1.0   # a real excursion
    err = 0.0
    for k in range(len(ts)):
        ref = np.array(_euler_of(Rs[:, k].reshape(3, 3)))
        d = E[:, k] - ref
        d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
        err = max(err, np.max(np.abs(d)))
    assert err < 1e-9, err          # measured 2.3e-12
