"""The 3-D reference sticks (docs/model.md section 14) against independent references: finite
differences of the desired inversion, and for reference="spacecraft" the continuous closed-loop
spacecraft motion integrated by scipy (solve_ivp, DOP853, rtol 1e-13) and differentiated by a
polynomial fit, as the planar inversion is checked in test_emulator.py."""
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxemu as je
from jaxemu.emulation.inversion3d import thrust_reference_3d

TRAJ = (-150.0, np.pi / 10, -np.pi / 12, 10.0)


@pytest.mark.parametrize("inversion", ["linear", "coupled"])
def test_desired_inversion_against_finite_differences(x64, params, inversion):
    tr = je.landing_trajectory_3d(*TRAJ)
    t = jnp.linspace(0.2, 9.8, 25)
    coll, roll, pitch, yaw = je.reference_sticks_3d(tr, t, params, inversion)

    def theta(s):
        hd = tr.height(s)
        tilt = jnp.cos(tr.roll(s).phi) * jnp.cos(tr.pitch(s).theta)
        return thrust_reference_3d(hd.dh, hd.d2h, tilt, params, inversion)

    eps = 1e-4
    th, _ = theta(t)
    d1 = (theta(t + eps)[0] - theta(t - eps)[0]) / (2 * eps)
    d2 = (theta(t + eps)[0] - 2 * th + theta(t - eps)[0]) / eps**2
    p = params
    np.testing.assert_allclose(coll, (d2 + p.act_a1 * d1 + p.act_a0 * th) / p.act_b0,
                               rtol=1e-6, atol=1e-8)
    # the desired lines have no curvature: roll and pitch sticks hold the damping's rate
    np.testing.assert_allclose(roll, p.k13 * (-TRAJ[1] / TRAJ[3]) / p.k12, rtol=1e-12)
    np.testing.assert_allclose(pitch, p.k15 * (-TRAJ[2] / TRAJ[3]) / p.k14, rtol=1e-12)
    # yaw: the tail rotor cancels the main rotor's torque reaction at the reference thrust,
    # Gamma_ref written out from the desired height (section 14's formula, not the returned one)
    hd = tr.height(t)
    tilt = jnp.cos(tr.roll(t).phi) * jnp.cos(tr.pitch(t).theta)
    gamma_ref = p.m_h * (p.g_h + hd.d2h - p.z_w * hd.dh) / (tilt if inversion == "coupled" else 1)
    assert float(jnp.ptp(gamma_ref)) > 1.0              # the thrust (so the yaw stick) varies
    np.testing.assert_allclose(yaw, -p.k_qz * (gamma_ref - p.m_h * p.g_h) / p.k16, rtol=1e-12,
                               atol=1e-15)
    if inversion == "coupled":
        # the rotor thrust of Eq. 7 at theta_ref, tilted by the desired roll and pitch, gives
        # the helicopter the desired vertical acceleration (section 14's heave equation)
        up = je.rotor_thrust(th, p) * tilt / p.m_h - p.g_h + p.z_w * hd.dh
        np.testing.assert_allclose(up, hd.d2h, rtol=1e-9, atol=1e-9)
        # and the helicopter's yaw rate equation at that rotor thrust (Eq. 7) stays at rest
        rdot = p.k16 * yaw + p.k_qz * (je.rotor_thrust(th, p) - p.m_h * p.g_h)
        np.testing.assert_allclose(rdot, 0.0, atol=1e-9)


def _closed_loop_solution(params, tr):
    ctrl = je.trajectory_controller_3d(tr)

    def rhs(t, x):
        s = je.SpacecraftState3D(*x)
        return np.array([float(v) for v in je.spacecraft3d_dynamics(
            s, je.clip_thrust_3d(ctrl(t, s, params), params), params)])

    x0 = np.array([float(v) for v in je.spacecraft3d_at_rest(-TRAJ[0], TRAJ[1], TRAJ[2],
                                                             params)])
    return ctrl, rhs, solve_ivp(rhs, (0.0, 3.5), x0, method="DOP853", rtol=1e-13, atol=1e-13,
                                dense_output=True)


def _derivs(tau, y, t0, order):
    """y and its derivatives at t0 from a degree-8 polynomial fit over tau."""
    c = np.polynomial.polynomial.Polynomial.fit(tau - t0, y, 8).convert()
    return [float(c.deriv(k)(0.0)) if k else float(c(0.0)) for k in range(order + 1)]


@pytest.mark.parametrize("inversion", ["linear", "coupled"])
@pytest.mark.parametrize("t0", [0.5, 2.5])
def test_spacecraft_inversion_against_the_integrated_motion(x64, params, inversion, t0):
    tr = je.landing_trajectory_3d(*TRAJ)
    ctrl, rhs, sol = _closed_loop_solution(params, tr)
    tau = np.linspace(t0 - 0.1, t0 + 0.1, 81)
    xs = sol.sol(tau)                               # (12, len(tau))
    dx = np.stack([rhs(s, xs[:, i]) for i, s in enumerate(tau)], 1)
    dh, d2h = -xs[5], -dx[5]
    tilt = np.cos(xs[6]) * np.cos(xs[7])
    th = np.array([float(thrust_reference_3d(a, b, c, params, inversion)[0])
                   for a, b, c in zip(dh, d2h, tilt)])
    th0, dth, d2th = _derivs(tau, th, t0, 2)
    p = params
    coll, roll, pitch, yaw = je.field_reference_sticks_3d(
        je.SpacecraftState3D(*sol.sol(t0)), t0,
        je.closed_loop_field(ctrl, (), params, rhs=je.plants.spacecraft3d.clipped_rhs_3d),
        params, inversion)
    expect = (d2th + p.act_a1 * dth + p.act_a0 * th0) / p.act_b0
    assert float(coll) == pytest.approx(expect, rel=1e-6, abs=1e-7)
    # attitude: with the spacecraft's body rates, the helicopter's rate equations under the
    # reference sticks reproduce the spacecraft's angular accelerations (fitted)
    x0 = sol.sol(t0)
    for k, stick, damp, eff in ((9, roll, p.k13, p.k12), (10, pitch, p.k15, p.k14)):
        rate = _derivs(tau, xs[k], t0, 1)[1]
        assert -damp * x0[k] + eff * float(stick) == pytest.approx(rate, rel=1e-6, abs=1e-8)
    # Gamma_ref of section 14 written out at the spacecraft's state (its vertical motion)
    tilt0 = np.cos(x0[6]) * np.cos(x0[7]) if inversion == "coupled" else 1.0
    gamma = p.m_h * (p.g_h - rhs(t0, x0)[5] + p.z_w * x0[5]) / tilt0
    rdot = -p.k17 * x0[11] + p.k16 * float(yaw) + p.k_qz * (gamma - p.m_h * p.g_h)
    assert rdot == pytest.approx(_derivs(tau, xs[11], t0, 1)[1], rel=1e-6, abs=1e-8)
