"""Margins of the feedback loops (docs/model.md section 13) against python-control, a loop known in
closed form, the differentiable penalty against finite differences, and the CLI."""
import json
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from jaxemu.analysis import stability as S
from jaxemu.analysis import requirements as R
from jaxemu.margins import main

from conftest import lapack_calls

GAIN_SETS = [je.default_gains("feedback"), je.Gains(0.06, 0.035, 0.01, 1.0, 0.2, 0.5, 0, 0),
             je.Gains(0.25, 0.09, 0.2, 4.0, 0.7, 2.0, 0, 0)]


@pytest.mark.parametrize("gi", range(len(GAIN_SETS)))
@pytest.mark.parametrize("loop", S.LOOPS)
def test_margins_match_python_control(x64, params, gi, loop):
    """Tolerances within 10 x the largest differences measured over these six loops
    (python-control 0.10.2): crossings and margins 2.4e-8 relative, the disk margin 1.5e-6
    (python-control's own 40000-point grid); the JAX grid version 8.3e-5 (GM), 7.2e-6 (PM),
    6.0e-6 (DM) off the refined one (linear interpolation on 2048 points)."""
    control = pytest.importorskip("control")
    g = GAIN_SETS[gi]
    m = S.loop_margins(g, loop, params)
    L = control.tf(*S.loop_transfer_function(g, loop, params), 0.01)
    gm, pm, sm, wpc, wgc, _ = control.stability_margins(L, method="frd")
    dm, _, _ = control.disk_margins(L, S.frequency_grid(0.01, 40000))
    assert m["stable"] == bool(np.all(np.abs(control.poles(control.feedback(L, 1))) < 1))
    assert m["gain_margin_db"] == pytest.approx(20 * math.log10(gm), rel=2e-7)
    assert m["phase_margin_deg"] == pytest.approx(pm, rel=2e-7)
    assert m["gain_crossover_rad_s"] == pytest.approx(wgc, rel=2e-7)
    assert m["phase_crossover_rad_s"] == pytest.approx(wpc, rel=2e-7)
    assert m["ms"] == pytest.approx(1 / sm, rel=2e-7)
    assert m["disk_alpha"] == pytest.approx(dm, rel=1.5e-5)
    assert m["delay_margin_s"] == pytest.approx(math.radians(pm) / wgc, rel=2e-7)
    # the differentiable grid version agrees with the refined one
    gm_ = S.grid_margins(g, loop, params)
    assert float(gm_.gain_margin_db) == pytest.approx(m["gain_margin_db"], rel=8e-4)
    assert float(gm_.phase_margin_deg) == pytest.approx(m["phase_margin_deg"], rel=7e-5)
    assert float(gm_.delay_margin_s) == pytest.approx(m["delay_margin_s"], rel=6e-5)
    assert m["ms"] <= float(gm_.ms) <= 1.009 * m["ms"]        # soft max: <= soft log(n) above


@pytest.mark.parametrize("K, d", [(20.0, 0), (20.0, 2), (5.0, 5)])
def test_a_delayed_integrator_is_reproduced_in_closed_form(K, d):
    """L(z) = K T / (z - 1) z^-d: |L| = K T / (2 sin(w T / 2)), arg L = -pi/2 - w T (1/2 + d).
    Gain crossover sin(w_c T/2) = K T/2, PM = pi/2 - w_c T (1/2 + d), phase crossover at
    w_180 = pi / (T (1 + 2 d)) with GM = 2 sin(w_180 T / 2) / (K T)."""
    T = 0.01
    resp = lambda w: K * T / (np.exp(1j * w * T) - 1) * np.exp(-1j * w * T * d)
    # closed-loop poles: z^(d+1) - z^d + K T = 0
    poles = np.roots(np.r_[1.0, -1.0, np.zeros(d), K * T])
    m = S.margins_of(resp, poles, T)
    wc = 2 / T * math.asin(K * T / 2)
    pm = math.pi / 2 - wc * T * (0.5 + d)
    assert m["gain_crossover_rad_s"] == pytest.approx(wc, rel=1e-9)
    assert m["phase_margin_deg"] == pytest.approx(math.degrees(pm), rel=1e-9)
    assert m["delay_margin_s"] == pytest.approx(pm / wc, rel=1e-9)
    if d == 0:
        assert m["gain_margin_db"] == math.inf          # the phase reaches -180 only at pi/T
    else:
        w180 = math.pi / (T * (1 + 2 * d))
        gm = 2 * math.sin(w180 * T / 2) / (K * T)
        assert m["phase_crossover_rad_s"] == pytest.approx(w180, rel=1e-9)
        assert m["gain_margin_db"] == pytest.approx(20 * math.log10(gm), rel=1e-9)
    assert m["stable"]


def test_the_penalty_is_zero_when_met_and_its_gradient_matches_differences(x64, params):
    g = je.default_gains("feedback")                 # height PM 39.6 deg, Ms 1.84
    met = R.MarginRequirements(6.0, 30.0, 2.5, 0.05)
    assert float(R.margin_penalty(g, params, met)) == 0.0
    req = R.MarginRequirements(6.0, 45.0, 1.8, 0.05)
    # one program gives the gradient and the penalty values the central differences take
    vg = jax.jit(jax.value_and_grad(
        lambda g: R.margin_penalty(g, params, req, height_scales=(1.0, 0.8))))
    f = lambda g: vg(g)[0]
    assert float(f(g)) > 0
    grad = vg(g)[1]
    for name in ("k_coll", "kd_coll", "ki_coll"):
        h = 1e-6 * abs(getattr(g, name))
        fd = (f(g._replace(**{name: getattr(g, name) + h}))
              - f(g._replace(**{name: getattr(g, name) - h}))) / (2 * h)
        assert float(getattr(grad, name)) == pytest.approx(float(fd), rel=1e-4), name
    assert float(grad.k_roll) == 0.0                 # the roll loop meets them all


def test_margins_along_a_rollout_are_the_hover_loop_scaled_by_cos_phi(x64, params):
    g = je.default_gains("feedback")
    r = je.simulate(je.landing_trajectory(-100.0, 0.6, 8.0), g, params, mode="feedback")
    along = S.margins_along(g, r, params, every=100)
    for i, t in enumerate(along["t"]):
        k = int(round(t / 0.01))
        c = math.cos(float(r.phi_h[k]))
        ref = S.loop_margins(R.scaled_loop(g, "height", c), "height", params)
        assert float(along["height"].phase_margin_deg[i]) == pytest.approx(
            ref["phase_margin_deg"], rel=1e-3)
        assert float(along["height"].gain_margin_db[i]) == pytest.approx(
            ref["gain_margin_db"], rel=1e-3)
    roll = S.loop_margins(g, "roll", params)
    np.testing.assert_allclose(along["roll"].phase_margin_deg, roll["phase_margin_deg"],
                               rtol=1e-3)


def _gains_file(tmp_path, mode, gains, name="g.json"):
    from jaxemu.io.gainsfile import write_gains_file
    p = str(tmp_path / name)
    write_gains_file(p, mode, gains, {})
    return p


def test_cli_writes_json_and_plots_and_a_pd_loop_is_stable(tmp_path, capsys):
    control = pytest.importorskip("control")
    gains = je.Gains(0.1, 0.04, 0.05, 1.0, 0.2, 0.0, 0, 0)        # roll: PD (ki = 0)
    g = _gains_file(tmp_path, "feedback", gains)
    out, png = tmp_path / "m.json", tmp_path / "bode.png"
    assert main([g, "--json", str(out), "--plot", str(png)]) == 0
    d = json.load(open(out))
    assert set(d) == {"height", "roll"}
    for loop in d.values():
        assert {"gain_margin_db", "phase_margin_deg", "disk_alpha", "disk_gain_range",
                "disk_phase_deg", "delay_margin_s", "gain_crossover_rad_s",
                "phase_crossover_rad_s", "ms", "stable"} <= set(loop)
    assert d["height"]["stable"] is True
    # the PD loop's unused integral state (eigenvalue 1) is no closed-loop pole: python-control,
    # with the PID's (1 - z^-1) cancelled (minreal), finds every pole inside the unit circle
    L = control.minreal(control.tf(*S.loop_transfer_function(gains, "roll", je.paper_params()),
                                   0.01), verbose=False)
    assert np.all(np.abs(control.poles(control.feedback(L, 1))) < 1)
    assert d["roll"]["stable"] is True
    assert d["roll"]["gain_margin_db"] == pytest.approx(20 * math.log10(
        control.stability_margins(L)[0]), rel=1e-6)
    assert png.stat().st_size > 50_000


#: A loop whose gain margin is infinite: the roll loop of a helicopter with a stiff roll
#: damping (k13 = 400 1/s) under a PI-D. On the paper's roll plant at dt = 0.01 no PID gains
#: have one (a random search of 1e5 sets found none): its ZOH model has a zero near z = -1
#: (at -0.97), whose phase lag takes L below -180 deg just before Nyquist; with k13 dt = 4 the
#: zero moves to -0.30 and the phase stays above -180 deg up to pi/dt.
INF_PARAMS = dict(k13=400.0)
INF_GAINS = je.Gains(0.1, 0.04, 0.05, 10.0, 0.02, 2.0, 0, 0)


def test_a_loop_with_infinite_gain_margin_is_inf_end_to_end(tmp_path, x64):
    """python-control agrees that the gain margin is infinite and the loop stable; the
    phase of L on a dense grid never reaches -180 deg in (0, pi/dt); `python -m
    jaxemu.margins GAINS --params P --json OUT` writes the string "inf"."""
    import subprocess
    import sys
    control = pytest.importorskip("control")
    from jaxemu.io.paramsfile import write_params_file
    p = je.paper_params().replace(**INF_PARAMS)
    L = control.tf(*S.loop_transfer_function(INF_GAINS, "roll", p), 0.01)
    gm, pm, *_ = control.stability_margins(L, method="frd")
    assert gm == math.inf and np.all(np.abs(control.poles(control.feedback(L, 1))) < 1)
    w = S.frequency_grid(0.01, 50_000)
    Lw = np.asarray(S.loop_response(INF_GAINS, "roll", p, w))
    assert not np.any((np.sign(Lw.imag[:-1]) != np.sign(Lw.imag[1:])) & (Lw.real[:-1] < 0))
    m = S.loop_margins(INF_GAINS, "roll", p)
    assert m["gain_margin_db"] == math.inf and m["stable"]
    assert m["phase_margin_deg"] == pytest.approx(pm, rel=1e-7)
    assert float(S.grid_margins(INF_GAINS, "roll", p).gain_margin_db) == math.inf
    gf = _gains_file(tmp_path, "feedback", INF_GAINS)
    pf = str(tmp_path / "p.json")
    write_params_file(pf, p)
    out = tmp_path / "m.json"
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    r = subprocess.run([sys.executable, "-m", "jaxemu.margins", gf, "--params", pf, "--json",
                        str(out)], cwd=root, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    d = json.load(open(out))
    assert d["roll"]["gain_margin_db"] == "inf" and d["roll"]["stable"] is True
    assert d["roll"]["phase_margin_deg"] == pytest.approx(pm, rel=1e-6)
    assert isinstance(d["height"]["gain_margin_db"], float)
    assert " inf " in r.stdout.splitlines()[-2] + " "


def test_cli_reports_an_unstable_loop_and_exits_0(tmp_path, capsys):
    g = _gains_file(tmp_path, "feedback", je.Gains(0.4, 0.12, 0.3, 6.0, 0.9, 3.0, 0, 0))
    out = tmp_path / "m.json"
    assert main([g, "--json", str(out)]) == 0
    assert "UNSTABLE" in capsys.readouterr().out
    d = json.load(open(out))
    assert d["height"]["stable"] is False and d["height"]["gain_margin_db"] is None
    assert max(math.hypot(*p) for p in d["height"]["closed_loop_poles"]) > 1


@pytest.mark.parametrize("case", ["paper", "literal", "malformed", "missing"])
def test_cli_refuses_what_has_no_loop_and_bad_files(tmp_path, case, capsys):
    if case in ("paper", "literal"):
        g = _gains_file(tmp_path, case, je.default_gains(case))
    elif case == "malformed":
        g = str(tmp_path / "bad.json")
        open(g, "w").write('{"mode": "feedback", "gains": {"k_coll": 1}}')
    else:
        g = str(tmp_path / "none.json")
    out = tmp_path / "m.json"
    assert main([g, "--json", str(out)]) == 2
    assert not out.exists()
    if case in ("paper", "literal"):
        assert "feedback" in capsys.readouterr().err


def test_the_margin_penalty_has_no_batched_lapack_call(params):
    """Frequency responses use `jaxemu.core.linsolve` (no LAPACK); what LAPACK is left (the ZOH's
    expm, the spectral radius's eig and its derivative) is unbatched: batched LAPACK kernels
    were seen to deadlock XLA's 2-thread CPU pool."""
    import re
    from jaxemu.analysis.requirements import MarginRequirements, margin_penalty
    req = MarginRequirements(6.0, 45.0, 2.0, 0.03)
    hlo = jax.jit(jax.grad(lambda g: margin_penalty(g, params, req, height_scales=(1.0, 0.8)))
                  ).lower(je.default_gains("feedback")).as_text()
    calls = lapack_calls(hlo)
    assert any("geev" in ln for ln in calls)        # the test sees them (eig)
    for ln in calls:
        assert 'num_batch_dims = "0"' in ln, ln[:200]
    # 2048 frequencies, no (complex) LAPACK solve over them: loop_response is linsolve's
    hlo_l = jax.jit(lambda g: S.loop_response(g, "height", params, S.frequency_grid(0.01))
                    ).lower(je.default_gains("feedback")).as_text()
    assert not re.search(r"custom_call @lapack_[cz]", hlo_l)


def test_margins_along_a_rollout_keep_lapack_unbatched(params):
    """margins_along's samples go through lax.map: expm and eig unbatched (jaxemu.core.linsolve)."""
    r = je.simulate(je.landing_trajectory(-30.0, 0.2, 4.0), je.default_gains("feedback"),
                    params, mode="feedback", n_steps=40)
    idx = np.arange(0, 40, 10)
    x_h = jax.tree_util.tree_map(lambda a: jnp.asarray(a)[idx], r.helicopter)
    sticks = (jnp.asarray(r.delta_coll)[idx], jnp.asarray(r.delta_roll)[idx])
    hlo = jax.jit(lambda x, s: S._margins_at_samples(je.default_gains("feedback"), "height",
                                                      params, x, s, 0.01, None)
                  ).lower(x_h, sticks).as_text()
    calls = lapack_calls(hlo)
    assert any("geev" in ln for ln in calls)
    assert all('num_batch_dims = "0"' in ln for ln in calls)


# ------------------------------------------- margins tied to the time domain (NumPy loop)

def _plant_ss(loop, p):
    """The continuous plant of docs/model.md section 13 from its transfer function (written
    here, not the project's linearisation): P_h = act_b0 z_theta / ((s^2 + act_a1 s +
    act_a0) s (s - z_w)), P_phi = k12 / (s (s + k13))."""
    import scipy.signal
    if loop == "height":
        z_th = p.k_nl * p.c_atm**3 / (3.0 * p.m_h)
        num = [p.act_b0 * z_th]
        den = np.polymul([1.0, p.act_a1, p.act_a0], [1.0, -p.z_w, 0.0])
    else:
        num, den = [p.k12], [1.0, p.k13, 0.0]
    return scipy.signal.tf2ss(num, den)[:3]


def _closed_loop_output(loop, gains, p, *, scale=1.0, delay=0.0, n=6000, dt=0.01):
    """y_k of the sampled feedback loop after a unit impulse on the stick at k = 0: the PID
    u_k = scale (k e_k + kd (e_k - e_k-1)/dt + ki I_k), I_k = I_k-1 + dt e_k, e = -y, held
    over each step (ZOH) and delayed by `delay` seconds before the continuous plant (any
    delay, not only whole steps: x_k+1 = Phi x_k + G0 u_k-d + G1 u_k-d-1, the exact sampled
    model of a transport delay d dt + theta). At the gain crossover the delay turns L by
    exp(-j w delay) to within the sampled plant's aliases (|P(w + 2 pi/dt)| / |P(w)| < 1e-3
    for both loops)."""
    import scipy.linalg
    A, B, C = _plant_ss(loop, p)
    nx = A.shape[0]

    def flow(a):                         # (e^{A a}, int_0^a e^{A s} ds B)
        M = np.zeros((nx + 1, nx + 1))
        M[:nx, :nx], M[:nx, nx:] = A, B
        E = scipy.linalg.expm(M * a)
        return E[:nx, :nx], E[:nx, nx:]
    d = int(math.floor(delay / dt + 1e-9))
    theta = delay - d * dt
    Phi, _ = flow(dt)
    Pa, G0 = flow(dt - theta)
    G1 = Pa @ flow(theta)[1]
    k, kd, ki = (float(v) for v in S.pid_gains(gains, loop))
    x, integ, e_prev = np.zeros((nx, 1)), 0.0, 0.0
    u, y = np.zeros(n), np.zeros(n)
    for j in range(n):
        y[j] = (C @ x)[0, 0]
        e = -y[j]
        integ += dt * e
        u[j] = scale * (k * e + kd * (e - e_prev) / dt + ki * integ) + (j == 0)
        e_prev = e
        x = Phi @ x + G0 * (u[j - d] if j >= d else 0.0) + G1 * (u[j - d - 1] if j > d else 0.0)
    return y


def _growth_and_frequency(y, dt=0.01):
    """Growth rate per step and frequency [rad/s] of the mode that dominates the last tenth
    of y: the largest root z of z^2 = a z + b, with (a, b) the least-squares fit of
    y_k+1 = a y_k + b y_k-1 there (exact for a signal of one mode or one complex pair):
    (log |z|, |arg z| / dt)."""
    w = len(y) // 10
    v = y[-w:] / np.abs(y[-w:]).max()
    (a, b), *_ = np.linalg.lstsq(np.stack([v[1:-1], v[:-2]], 1), v[2:], rcond=None)
    z = np.roots([1.0, -a, -b])
    z = z[np.argmax(np.abs(z))]
    return math.log(abs(z)), abs(np.angle(z)) / dt


#: |growth rate| per step and relative frequency error measured at the delay margin itself
#: (height: 1.8e-11, 1.4e-10; roll: 4.8e-7, 8.4e-6, the sampled roll plant's aliases), the
#: tolerances below within 10 x those
_AT_DM = {"height": (2e-10, 1.4e-9), "roll": (4.8e-6, 8e-5)}


@pytest.mark.parametrize("loop", S.LOOPS)
def test_gain_and_delay_margins_are_where_the_simulated_loop_turns_unstable(x64, params, loop):
    """The default feedback gains (height GM 9.8 dB, DM 0.138 s; roll GM 21.4 dB, DM 0.096 s).
    With the loop gain times 10^(GM/20) x 0.97 the loop decays, x 1.03 it grows; with a delay
    of 0.9 DM it decays, 1.1 DM it grows (rates of 1.1e-3 to 1.5e-2 per step, measured). At
    the margin itself it neither grows nor decays and oscillates at the crossover (the phase
    crossover for the gain, measured to round-off, 1e-14; the gain crossover for the delay,
    `_AT_DM`)."""
    g = je.default_gains("feedback")
    m = S.loop_margins(g, loop, params)
    K, DM = 10 ** (m["gain_margin_db"] / 20), m["delay_margin_s"]
    rate = lambda **kw: _growth_and_frequency(_closed_loop_output(loop, g, params, **kw))
    assert rate(scale=0.97 * K)[0] < -1e-3
    assert rate(scale=1.03 * K)[0] > 1e-3
    assert rate(delay=0.9 * DM)[0] < -1e-3
    assert rate(delay=1.1 * DM)[0] > 1e-3
    r, f = rate(scale=K)
    assert abs(r) < 1e-11 and f == pytest.approx(m["phase_crossover_rad_s"], rel=1e-11)
    r, f = rate(delay=DM)
    tol_r, tol_f = _AT_DM[loop]
    assert abs(r) < tol_r and f == pytest.approx(m["gain_crossover_rad_s"], rel=tol_f)
    # as it is, the loop is stable: it decays
    assert rate()[0] < -1e-3


def test_an_unstable_gain_set_is_unstable_for_the_project_python_control_and_in_time(
        x64, params):
    control = pytest.importorskip("control")
    g = je.Gains(0.4, 0.12, 0.3, 6.0, 0.9, 3.0, 0, 0)
    m = S.loop_margins(g, "height", params)
    L = control.tf(*S.loop_transfer_function(g, "height", params), 0.01)
    pc = np.abs(control.poles(control.feedback(L, 1)))
    assert m["stable"] is False and pc.max() > 1
    assert max(abs(p) for p in m["closed_loop_poles"]) == pytest.approx(pc.max(), rel=1e-9)
    assert float(S.grid_margins(g, "height", params).spectral_radius) == pytest.approx(
        pc.max(), rel=1e-9)
    # the simulated loop grows at the rate of its largest pole
    r, f = _growth_and_frequency(_closed_loop_output("height", g, params, n=2000))
    big = control.poles(control.feedback(L, 1))[np.argmax(pc)]
    assert r == pytest.approx(math.log(pc.max()), rel=6e-9)         # measured 6.6e-10
    assert f == pytest.approx(abs(np.angle(big)) / 0.01, rel=7e-10)   # measured 6.9e-11
