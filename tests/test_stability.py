"""Margins of the feedback loops (docs/model.md section 13) against python-control, a loop known in
closed form, the differentiable penalty against finite differences, and the CLI."""
import json
import math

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
    control = pytest.importorskip("control")
    g = GAIN_SETS[gi]
    m = S.loop_margins(g, loop, params)
    L = control.tf(*S.loop_transfer_function(g, loop, params), 0.01)
    gm, pm, sm, wpc, wgc, _ = control.stability_margins(L, method="frd")
    dm, _, _ = control.disk_margins(L, S.frequency_grid(0.01, 40000))
    assert m["stable"] == bool(np.all(np.abs(control.poles(control.feedback(L, 1))) < 1))
    assert m["gain_margin_db"] == pytest.approx(20 * math.log10(gm), rel=1e-3)
    assert m["phase_margin_deg"] == pytest.approx(pm, rel=1e-3)
    assert m["gain_crossover_rad_s"] == pytest.approx(wgc, rel=1e-3)
    assert m["phase_crossover_rad_s"] == pytest.approx(wpc, rel=1e-3)
    assert m["ms"] == pytest.approx(1 / sm, rel=1e-3)
    assert m["disk_alpha"] == pytest.approx(dm, rel=1e-3)
    assert m["delay_margin_s"] == pytest.approx(math.radians(pm) / wgc, rel=1e-3)
    # the differentiable grid version agrees with the refined one
    gm_ = S.grid_margins(g, loop, params)
    assert float(gm_.gain_margin_db) == pytest.approx(m["gain_margin_db"], rel=1e-3)
    assert float(gm_.phase_margin_deg) == pytest.approx(m["phase_margin_deg"], rel=1e-3)
    assert float(gm_.delay_margin_s) == pytest.approx(m["delay_margin_s"], rel=1e-3)
    assert m["ms"] <= float(gm_.ms) <= 1.009 * m["ms"]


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
    f = jax.jit(lambda g: R.margin_penalty(g, params, req, height_scales=(1.0, 0.8)))
    assert float(f(g)) > 0
    grad = jax.grad(f)(g)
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


def test_cli_writes_json_with_inf_and_plots(tmp_path, capsys):
    g = _gains_file(tmp_path, "feedback", je.Gains(0.1, 0.04, 0.05, 1.0, 0.2, 0.0, 0, 0))
    out, png = tmp_path / "m.json", tmp_path / "bode.png"
    assert main([g, "--json", str(out), "--plot", str(png)]) == 0
    d = json.load(open(out))
    assert set(d) == {"height", "roll"}
    for loop in d.values():
        assert {"gain_margin_db", "phase_margin_deg", "disk_alpha", "disk_gain_range",
                "disk_phase_deg", "delay_margin_s", "gain_crossover_rad_s",
                "phase_crossover_rad_s", "ms", "stable"} <= set(loop)
    assert d["height"]["stable"] is True
    assert png.stat().st_size > 50_000
    # a PD roll loop on k12/(s(s+k13)) never reaches -180 deg before pi/dt? then GM is "inf"
    roll = S.loop_margins(je.Gains(0.1, 0.04, 0.05, 1.0, 0.2, 0.0, 0, 0), "roll", je.paper_params())
    if roll["gain_margin_db"] == math.inf:
        assert d["roll"]["gain_margin_db"] == "inf"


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
