"""Self-checks of the independent NumPy section-14 reference (tests/_reference3d.py); no jaxemu."""
import math

import numpy as np
from scipy.integrate import solve_ivp

from _reference3d import (derived, desired3d, helicopter3d_rhs, initial_states_3d, replay_3d,
                          reference_sticks3d, rk4, simulate_reference_3d, spec_params_3d)

PURE = [1, 0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0, 0, 0, 0]


def test_derived_constants_match_spec():
    d = derived(spec_params_3d())
    assert abs(d["theta_hover"] - 0.108599) < 1e-6
    assert abs(d["z_theta"] - 117.0) < 1e-12
    assert abs(d["sigma_coll"] - 3.16291e-5) < 1e-10


def test_hover_is_kept():
    P = spec_params_3d()
    for z0 in (0.0, -20.0):
        r = simulate_reference_3d(z0, 0.0, 0.0, 2.0, PURE, "paper", "linear", P, zf=z0)
        for c in ("x", "y", "z"):
            for craft in ("s", "h"):
                assert np.abs(r[f"{c}_{craft}"] - (z0 if c == "z" else 0.0)).max() < 1e-9
        for c in ("phi", "theta", "psi"):
            assert np.abs(r[c + "_s"]).max() < 1e-9 and np.abs(r[c + "_h"]).max() < 1e-9
        assert np.abs(r["xh"][:, 12] - derived(P)["theta_hover"]).max() < 1e-12


def test_rk4_helicopter_is_fourth_order():
    P = spec_params_3d()
    x0 = initial_states_3d(-30.0, 0.1, -0.05, P)[1]
    x0[3:6] = (1.0, -0.5, 0.8)
    x0[9:12] = (0.1, -0.2, 0.05)
    u = np.array([derived(P)["theta_hover"] + 0.01, 0.02, -0.015, 0.03])
    T = 1.0
    ex = solve_ivp(lambda t, x: helicopter3d_rhs(x, u, P), (0.0, T), x0, method="DOP853",
                   rtol=1e-10, atol=1e-12).y[:, -1]
    errs = []
    for dt in (0.01, 0.005):         # the SPEC step and half of it
        x = x0.copy()
        for _ in range(int(round(T / dt))):
            x = rk4(helicopter3d_rhs, x, u, P, dt)
        errs.append(np.abs(x - ex).max())
    ratio = errs[0] / errs[1]
    assert errs[1] > 1e-11           # far above solve_ivp's own error (~1e-13 here)
    assert 14.0 < ratio < 19.0, (errs, ratio)   # 2^4 = 16 (17.5 measured: near-asymptotic)


def test_planar_start_stays_planar_without_yaw_coupling():
    P = spec_params_3d(k_qz=0.0)
    gains = [1, 0.01, 0.1, 1, 0.01, 0.1, 1, 0.01, 0.1, 1, 0.01, 0.1, 0.001, 0.1, 0.1]
    for inv in ("linear", "coupled"):
        r = simulate_reference_3d(-150.0, math.pi / 10, 0.0, 3.0, gains, "paper", inv, P)
        for c in ("x", "theta", "psi"):
            assert np.abs(r[c + "_s"]).max() < 1e-12 and np.abs(r[c + "_h"]).max() < 1e-12
        assert np.abs(r["delta_pitch"]).max() < 1e-12 and np.abs(r["delta_yaw"]).max() < 1e-12


def test_coupled_reference_derivatives_are_exact():
    """Coupled delta_collref against a 6th-order finite-difference of theta_ref (check only)."""
    P = spec_params_3d()
    traj = dict(z0=-75.0, phi0=math.pi / 5, pitch0=-math.pi / 8, tf=10.0)
    th = lambda t: 3 * P["m_h"] * (P["g_h"] + desired3d(t, traj)["d2h"] - P["z_w"] * desired3d(t, traj)["dh"]) / (
        math.cos(desired3d(t, traj)["phi"]) * math.cos(desired3d(t, traj)["theta"])) / (
        P["k_nl"] * P["c_atm"] ** 3) + 1.5 / P["c_atm"]
    h = 1e-3
    for t in (0.0, 3.3, 7.0):
        d1 = (th(t + h) - th(t - h)) / (2 * h)
        d2 = (th(t + h) - 2 * th(t) + th(t - h)) / h ** 2
        want = (d2 + P["act_a1"] * d1 + P["act_a0"] * th(t)) / P["act_b0"]
        assert abs(reference_sticks3d(t, traj, P, "coupled")[0] - want) < 1e-6


def test_replay_reproduces_the_rollout():
    P = spec_params_3d(preset="mars")
    for mode in ("paper", "literal", "feedback"):
        g = [0.5, 0.01, 0.05] * 4 + [0.0005, 0.1, 0.1] if mode == "feedback" else PURE
        r = simulate_reference_3d(-40.0, 0.2, -0.1, 1.0, g, mode, "coupled", P)
        thrusts = np.stack([r[k] for k in ("f1", "f2", "f3", "f4", "n_yaw")], 1)
        sticks = np.stack([r["delta_" + k] for k in ("coll", "roll", "pitch", "yaw")], 1)
        xs, xh = replay_3d(r["xs"][0], r["xh"][0], thrusts, sticks, P)
        assert np.array_equal(xs, r["xs"]) and np.array_equal(xh, r["xh"])
        assert len(r["t"]) == 101 and len(r["f1"]) == 100
