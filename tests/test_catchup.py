"""The collective catch-up (jaxemu.emulation.catchup, docs/model.md section 16.3): after N steps
the actuator is on the state the inversion assumes (closed form of the inversion, solve_ivp of
the actuator), the start error it removes, and its refusals."""
import numpy as np
import pytest

import jaxemu as je

Z0, PHI0, TF = -100.0, 0.2, 10.0


def _collref(n, mode="feedback", **kw):
    r = je.simulate(je.landing_trajectory(Z0, PHI0, TF), je.default_gains(mode), je.paper_params(),
                    mode=mode, catch_up=n, **kw)
    return np.asarray(r.delta_collref, float), r


@pytest.mark.parametrize("n", [2, 5, 12])
def test_after_n_steps_the_actuator_is_on_the_state_the_inversion_assumes(x64, n):
    """The corrections (the reference with the catch-up minus without: the desired-trajectory
    reference does not see the helicopter) drive the actuator mismatch m0 = (theta_hover -
    theta_req(0), -theta_req'(0)) to zero at step n: theta_req from the linear inversion of the
    cubic written out here, the actuator integrated by solve_ivp with the sticks held. Measured
    residual 2.3-4.3e-7 rad / 3.5-4.3e-6 rad/s (the corrections are computed on the RK4 step,
    the reference here is the exact flow) where no catch-up leaves 0.018-0.050 rad /
    0.17-0.32 rad/s."""
    from scipy.integrate import solve_ivp
    p = je.paper_params()
    with_c, _ = _collref(n)
    without, _ = _collref(0)
    c = with_c - without
    assert np.all(c[n:] == 0.0) and np.all(np.abs(c[:n]) > 0)
    zf = 0.0
    a2, a3 = 3 * (zf - Z0) / TF**2, -2 * (zf - Z0) / TF**3     # z(t) = z0 + a2 t^2 + a3 t^3
    z_theta = p.k_nl * p.c_atm**3 / (3 * p.m_h)
    d2h, d3h = -2 * a2, -6 * a3                                # h = -z, at t = 0 (dh = 0)
    th0 = p.theta_hover + d2h / z_theta
    dth0 = (d3h - p.z_w * d2h) / z_theta
    m = np.array([p.theta_hover - th0, -dth0])
    m_free = m.copy()
    rhs = lambda t, x, u: [x[1], -p.act_a1 * x[1] - p.act_a0 * x[0] + p.act_b0 * u]
    for k in range(n):
        m = solve_ivp(rhs, (0, 0.01), m, args=(c[k],), rtol=1e-12, atol=1e-14).y[:, -1]
        m_free = solve_ivp(rhs, (0, 0.01), m_free, args=(0.0,), rtol=1e-12, atol=1e-14).y[:, -1]
    assert abs(m[0]) <= 1e-6 and abs(m[1]) <= 1e-5, m
    assert abs(m_free[0]) > 1e-2 and abs(m_free[1]) > 0.1, m_free


def test_it_removes_most_of_the_start_error_of_the_steepest_landing(x64):
    """The steepest default landing (6|z0|/tf^2 = 11.7 m/s^2), default feedback gains on the
    spacecraft reference, float64: max|e_z| 0.0356 m without, 0.0039 m with 5 steps, the roll
    untouched."""
    tr = je.landing_trajectory(-165.0, -0.105, 9.2)
    g, p = je.default_gains("feedback"), je.paper_params()
    kw = dict(mode="feedback", reference="spacecraft", inversion="coupled")
    e0 = je.tracking_errors(je.simulate(tr, g, p, **kw))
    e5 = je.tracking_errors(je.simulate(tr, g, p, catch_up=5, **kw))
    assert float(e5.max_ez) < 0.15 * float(e0.max_ez), (float(e5.max_ez), float(e0.max_ez))
    assert float(e5.max_ephi) == pytest.approx(float(e0.max_ephi), rel=1e-3)


@pytest.mark.parametrize("kw, match", [
    ({"catch_up": -1}, r"catch_up must be an int of steps in \[0, 100\]"),
    ({"catch_up": True}, r"catch_up must be an int"),
    ({"catch_up": 2.0}, r"catch_up must be an int"),
    ({"catch_up": 101}, r"catch_up must be an int"),
    ({"catch_up": 5, "track": "position", "reference": "spacecraft", "inversion": "coupled"},
     r'catch_up is for track="attitude"'),
])
def test_bad_values_are_refused_before_compiling(kw, match):
    with pytest.raises(ValueError, match=match):
        je.simulate(je.landing_trajectory(Z0, PHI0, TF), je.default_gains("feedback"),
                    je.paper_params(), mode="feedback", **kw)


def test_3d_refuses_it_and_a_gains_file_records_it(tmp_path):
    with pytest.raises(ValueError, match=r"catch_up=5 is not available in 3-D yet"):
        je.simulate(je.landing_trajectory_3d(-100.0, 0.1, 0.1, 10.0),
                    je.default_gains_3d("feedback"), je.paper_params(), mode="feedback",
                    catch_up=5)
    from jaxemu.io.gainsfile import load_gains_file, write_gains_file
    path = str(tmp_path / "g.json")
    write_gains_file(path, "feedback", je.default_gains("feedback"),
                     {"reference": "spacecraft", "catch_up": 5})
    assert load_gains_file(path)["options"]["catch_up"] == 5
