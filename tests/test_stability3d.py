"""Margins of the 3-D feedback law's pitch and yaw loops (docs/model.md sections 13 and 14)
against python-control, with the loop built there independently: the continuous plant
k14/(s (s + k15)) (or k16/(s (s + k17))) sampled with a zero-order hold by python-control, times
the discrete PID of Eq. 11/12 written out. Tolerances as test_stability.py's (2e-7 relative on
crossings and margins, measured differences below 1e-8)."""
import math

import numpy as np
import pytest

import jaxemu as je
from jaxemu.analysis import stability as S

GAINS = [je.default_gains_3d("feedback"),
         je.default_gains_3d("feedback")._replace(k_pitch=3.0, kd_pitch=0.5, ki_pitch=1.0,
                                                  k_yaw=2.0, kd_yaw=0.05, ki_yaw=0.0)]


def _independent_loop(control, g, loop, p, dt=0.01):
    b, a = {"pitch": (p.k14, p.k15), "yaw": (p.k16, p.k17)}[loop]
    P = control.sample_system(control.tf([b], [1.0, a, 0.0]), dt, method="zoh")
    k, kd, ki = {"pitch": (g.k_pitch, g.kd_pitch, g.ki_pitch),
                 "yaw": (g.k_yaw, g.kd_yaw, g.ki_yaw)}[loop]
    z = control.tf([1.0, 0.0], [1.0], dt)
    C = k + kd * (1 - 1 / z) / dt + ki * dt / (1 - 1 / z)
    return control.minreal(C * P, verbose=False)


@pytest.mark.parametrize("gi", range(len(GAINS)))
@pytest.mark.parametrize("loop", ["pitch", "yaw"])
def test_attitude_loop_margins_match_python_control(x64, params, gi, loop):
    control = pytest.importorskip("control")
    g = GAINS[gi]
    m = S.loop_margins(g, loop, params)
    L = _independent_loop(control, g, loop, params)
    gm, pm, sm, wpc, wgc, _ = control.stability_margins(L, method="frd")
    assert m["stable"] == bool(np.all(np.abs(control.poles(control.feedback(L, 1))) < 1))
    assert m["gain_margin_db"] == pytest.approx(20 * math.log10(gm), rel=2e-7)
    assert m["phase_margin_deg"] == pytest.approx(pm, rel=2e-7)
    assert m["gain_crossover_rad_s"] == pytest.approx(wgc, rel=2e-7)
    assert m["ms"] == pytest.approx(1 / sm, rel=2e-7)
    gm_ = S.grid_margins(g, loop, params)
    assert float(gm_.phase_margin_deg) == pytest.approx(m["phase_margin_deg"], rel=1e-4)


def test_3d_gains_close_four_loops_and_the_planar_two_are_unchanged(x64, params):
    g3 = je.default_gains_3d("feedback")
    g2 = je.default_gains("feedback")
    assert S.loops_of(g3) == ("height", "roll", "pitch", "yaw") and S.loops_of(g2) == S.LOOPS
    for loop in S.LOOPS:                 # the same heave and roll PIDs: the same margins
        a, b = S.loop_margins(g3, loop, params), S.loop_margins(g2, loop, params)
        assert a["phase_margin_deg"] == b["phase_margin_deg"]
    with pytest.raises(ValueError, match="hover only"):
        S.loop_plant("pitch", params, x_h=je.helicopter_init(10.0, 0.0, params),
                     sticks=(0.0, 0.0))


def test_the_margin_penalty_covers_the_pitch_loop(x64, params):
    """A pitch PID that breaks a 30 deg phase-margin bound is penalised (the default loops meet it)."""
    from jaxemu.analysis.requirements import margin_penalty
    req = je.MarginRequirements(min_phase_margin_deg=30.0)
    good = je.default_gains_3d("feedback")
    bad = good._replace(k_pitch=40.0, kd_pitch=0.0, ki_pitch=0.0)
    assert S.loop_margins(bad, "pitch", params)["phase_margin_deg"] < 30
    assert float(margin_penalty(good, params, req)) == 0.0
    assert float(margin_penalty(bad, params, req)) > 0.0
