"""Identification from flight logs (docs/model.md section 12): recovery of constants 20 % off the
defaults from logs flown by an independent integrator (scipy's solve_ivp of the equations of
section 3 written here in NumPy), honest sigmas, a model-mismatch log reported as a misfit,
the identifiability report, strict logs and command line, the params file everywhere, and the
identified spread."""
import functools
import json
import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from benchmarks.identify import reference_flight
from jaxemu.io.flightlog import FlightLog, read_log, write_log
from jaxemu.analysis.identification import DEFAULT_FREE, identify, output_error, prepare_segments
from jaxemu.io.paramsfile import load_params_file
from jaxemu.scenarios.spread import spread_from_file

P0 = je.paper_params()
OFF = {"act_a1": 1.2, "act_a0": 0.8, "act_b0": 0.85, "k_nl": 1.2, "z_w": 0.8, "y_v": 1.2,
       "k12": 0.8, "k13": 1.2}
TRUTH = P0.replace(**{k: getattr(P0, k) * v for k, v in OFF.items()})
NOISE = (0.02, 0.002, 0.02, 0.002)          # z [m], phi [rad], y [m], theta0 [rad]


# ------------------------------------------------- an independent flight: solve_ivp, NumPy

@functools.lru_cache(maxsize=None)
def _reference_flight(p, seconds, seed, jitter, tau_roll=0.0, wind_y=0.0, rate=50.0,
                      h0=50.0):
    """(t, coll, roll, states (N, 8)): `benchmarks.identify.reference_flight`, the flight
    written apart from jaxemu (plain NumPy plant, solve_ivp), cached per arguments."""
    return reference_flight(p, seconds, seed, rate=rate, jitter=jitter, h0=h0,
                            tau_roll=tau_roll, wind_y=wind_y)


def _log(p=None, seconds=30.0, seed=0, jitter=0.3, missing=0.05, theta0=False, noise=NOISE,
         **effects):
    """A FlightLog of `_reference_flight` with Gaussian noise and missing measured cells."""
    t, coll, roll, X = _reference_flight(TRUTH if p is None else p, seconds, seed, jitter,
                                         **effects)
    rng = np.random.default_rng(seed)
    meas = {"z": -X[:, 0], "phi": X[:, 2], "y": X[:, 6], "theta0": X[:, 4]}
    out = {}
    for i, k in enumerate(("z", "phi", "y", "theta0")):
        v = meas[k] + noise[i] * rng.standard_normal(len(t))
        v[rng.random(len(t)) < missing] = np.nan
        out[k] = v
    if not theta0:
        out["theta0"] = np.full(len(t), np.nan)
    return FlightLog(t, coll, roll, out["z"], out["phi"], out["y"], out["theta0"],
                     f"reference{seed}")


def _logs(theta0=False, n=2, seconds=30.0, jitter=0.3, missing=0.05, truth=None):
    return [_log(truth, seconds, 10 + i, jitter, missing, theta0) for i in range(n)]


def test_the_reference_flight_is_rk4_of_the_model_to_its_truncation_error(x64):
    """The independent log and jaxemu's helicopter (RK4, the identification's model) agree,
    from the same initial state and sticks, to RK4's O(dt^4) error: measured 2.9e-6 (in
    dtheta0) over 4 s at dt = 0.01, 16-18 x that at dt = 0.02; a wrong term on either side
    would not (this ties the test's plant to docs/model.md section 3)."""
    from jaxemu.plants.helicopter import HelicopterState, Sticks, helicopter_step
    t, coll, roll, X = _reference_flight(TRUTH, 4.0, 0, 0.0)
    assert np.ptp(X[:, 0]) > 0.5 and np.ptp(X[:, 2]) > 0.03      # it is excited
    err = []
    for sub in (2, 1):                       # RK4 steps of 0.01 and 0.02 s per interval
        step = jax.jit(lambda x, u: helicopter_step(x, u, TRUTH, dt=0.02 / sub)[0])
        x = HelicopterState(*X[0])
        for k in range(len(t) - 1):
            for _ in range(sub):
                x = step(x, Sticks(coll[k], roll[k]))
        err.append(np.abs(np.array(x) - X[-1]))
    assert err[0].max() <= 1e-5, err[0]
    assert 12 <= err[1].max() / err[0].max() <= 22          # fourth order: 2^4


@pytest.mark.parametrize("theta0", [False, True])
def test_recovers_constants_20_percent_off_the_defaults(theta0):
    """Two 30 s logs flown by solve_ivp (not the fit's own RK4), a non-uniform time base, 5 %
    of the measured cells missing: every constant within 5 % (actuator, theta0 not logged)
    or 2 %, and within 2.5 reported sigmas of the truth (measured at most 1.8)."""
    logs = _logs(theta0)
    assert np.ptp(np.diff(logs[0].t)) > 0.005 and np.isnan(logs[0].z).any()
    r = identify(logs, P0)
    for n in DEFAULT_FREE:
        est, tr = float(getattr(r.params, n)), float(getattr(TRUTH, n))
        tol = 0.05 if (n.startswith("act_") and not theta0) else 0.02
        assert abs(est / tr - 1) <= tol, (n, est, tr)
        assert abs(est - tr) <= 2.5 * r.std[n], (n, est, tr, r.std[n])
    assert r.fit["rms_z"] <= 1.5 * 0.02
    assert all(r.identifiable) and 0.8 < r.residual_sigma < 1.2
    # the model fits: residuals at the noise in every channel, no misfit reported
    assert r.converged and not r.misfit
    assert set(r.noise_ratio) == ({"z", "phi", "y", "theta0"} if theta0 else {"z", "phi", "y"})
    assert all(0.9 < v < 1.1 for v in r.noise_ratio.values()), r.noise_ratio
    assert all(abs(v) < 0.06 for v in r.residual_acf1.values()), r.residual_acf1
    np.testing.assert_allclose(np.diag(r.correlation), 1.0, rtol=1e-9)
    assert ("rms_theta0" in r.fit) == theta0


def test_a_steady_wind_the_model_lacks_is_reported_as_a_misfit(tmp_path, capsys):
    """A 20 s log flown in a steady 2 m/s lateral wind (y_v (v_y - 2) in the independent
    plant; the identified model has still air): the fit cannot absorb it, its residual RMS is
    several times the noise (measured: phi 4-17 x, y 3-10 x) and the command line says the
    model misfits, in its output, its report and the params file."""
    from tuning.identify import main
    log = str(tmp_path / "windy.csv")
    write_log(log, _log(None, 20.0, 3, 0.0, 0.0, wind_y=2.0))
    out, rep = tmp_path / "heli.json", tmp_path / "rep.json"
    assert main([log, "--out", str(out), "--json", str(rep)]) == 0
    text = capsys.readouterr().out
    assert "WARNING: model misfit" in text
    d = json.load(open(rep))
    assert d["misfit"] is True and d["misfit_factor"] == 2.0
    assert d["noise_ratio"]["phi"] >= 2 and d["noise_ratio"]["y"] >= 2, d["noise_ratio"]
    assert d["fit"]["rms_y"] >= 2 * 0.02 and d["fit"]["rms_phi"] >= 2 * 0.002
    pf = json.load(open(out))
    assert pf["misfit"] is True and pf["noise_ratio"] == d["noise_ratio"]
    assert d["residual_acf1"]["phi"] > 0.5 and d["residual_acf1"]["y"] > 0.5


def test_a_roll_lag_the_fit_absorbs_shows_as_correlated_residuals(tmp_path, capsys):
    """A first-order roll-actuator lag of 0.15 s: the fit absorbs most of it into k12 and k13
    (measured: k12 61 % off with a 0.4 % sigma), the residual RMS stays under 2 x the noise
    (phi 1.67 x), so no misfit is claimed, but the residuals are correlated (lag-1
    autocorrelation of phi 0.62 where white noise gives 0 +- 0.06) and the command line says
    so. (The honest limit of a residual-size test.)"""
    from tuning.identify import main
    log = str(tmp_path / "lag.csv")
    write_log(log, _log(None, 20.0, 3, 0.0, 0.0, tau_roll=0.15))
    rep = tmp_path / "rep.json"
    assert main([log, "--out", str(tmp_path / "h.json"), "--json", str(rep)]) == 0
    assert "NOTE: correlated residuals" in capsys.readouterr().out
    d = json.load(open(rep))
    assert d["misfit"] is False and 1.3 < d["noise_ratio"]["phi"] < 2
    assert d["residual_acf1"]["phi"] > 0.5
    assert abs(d["estimates"]["k12"]["value"] / float(TRUTH.k12) - 1) > 0.3


def test_m_h_free_as_well_is_flagged_not_identifiable():
    logs = _logs(n=1, seconds=20.0, jitter=0.0, missing=0.0)
    free = DEFAULT_FREE + ("m_h",)
    r = identify(logs, P0, free)
    assert list(r.identifiable).count(False) == 1
    d = r.directions[~np.asarray(r.identifiable)][0]
    i, j = free.index("k_nl"), free.index("m_h")
    assert abs(d[i]) > 0.6 and abs(d[j]) > 0.6 and abs(d[i]) ** 2 + abs(d[j]) ** 2 > 0.99
    # the combination held at the prior: k_nl and m_h moved together only as their ratio does
    ratio = float(r.params.k_nl / r.params.m_h)
    assert ratio == pytest.approx(float(TRUTH.k_nl / TRUTH.m_h), rel=0.02)


def test_the_output_error_gradient_matches_central_differences(x64):
    logs = _logs(n=1, seconds=4.0, missing=0.1)
    seg = prepare_segments(logs, P0, dt=0.01, segment=2.0)
    sig = jnp.asarray([0.02, 0.002, 0.02, 0.002])
    xi = jnp.zeros((seg.x_init.shape[0], 8))
    # one program gives the gradient and the loss values the central differences take
    vg = jax.jit(jax.value_and_grad(
        lambda u: jnp.sum(output_error(u, xi, seg, P0, DEFAULT_FREE, sig, 1e3) ** 2)))
    loss = lambda u: vg(u)[0]
    u0 = jnp.full(8, 0.05)
    g = vg(u0)[1]
    for i in range(8):
        h = 1e-6
        e = jnp.zeros(8).at[i].set(h)
        fd = (loss(u0 + e) - loss(u0 - e)) / (2 * h)
        assert float(g[i]) == pytest.approx(float(fd), rel=1e-5), DEFAULT_FREE[i]


def test_a_log_round_trips_with_its_empty_cells(tmp_path):
    lg = _logs(theta0=True, n=1, seconds=2.0)[0]
    p = str(tmp_path / "l.csv")
    write_log(p, lg)
    back = read_log(p)
    for k in ("t", "coll", "roll", "z", "phi", "y", "theta0"):
        np.testing.assert_array_equal(getattr(back, k), getattr(lg, k), err_msg=k)
    assert ",," in open(p).read() or ",\n" in open(p).read()        # missing = empty cell


BAD = {
    "missing column": ("t,delta_coll,delta_roll,z,phi\n0,0.1,0,-50,0\n0.02,0.1,0,-50,0\n",
                       "missing required column"),
    "non-monotone t": ("t,delta_coll,delta_roll,z,phi,y\n0,0.1,0,-50,0,0\n0.02,0.1,0,-50,0,0\n"
                       "0.02,0.1,0,-50,0,0\n", "row 3: t"),
    "non-finite stick": ("t,delta_coll,delta_roll,z,phi,y\n0,0.1,0,-50,0,0\n0.02,nan,0,-50,0,0\n",
                         "row 2: delta_coll"),
    "one row": ("t,delta_coll,delta_roll,z,phi,y\n0,0.1,0,-50,0,0\n", "at least two rows"),
    "text": ("t,delta_coll,delta_roll,z,phi,y\n0,0.1,0,-50,0,0\n0.02,0.1,0,abc,0,0\n",
             "row 2: z"),
    # a file cut short in its last row: not a missing sample plus a value
    "short row": ("t,delta_coll,delta_roll,z,phi,y\n0,0.1,0,-50,0,0\n0.02,0.1,0,-50,0,0\n"
                  "0.04,0.1,0\n", "row 3: has 3 cells, the header has 6"),
    "long row": ("t,delta_coll,delta_roll,z,phi,y\n0,0.1,0,-50,0,0\n0.02,0.1,0,-50,0,0,7\n",
                 "row 2: has 7 cells, the header has 6"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_logs_exit_2_naming_file_and_row_and_write_nothing(tmp_path, capsys, case):
    from tuning.identify import main
    content, match = BAD[case]
    good = tmp_path / "good.csv"
    write_log(str(good), _logs(n=1, seconds=2.0)[0])
    bad = tmp_path / "bad.csv"
    bad.write_text(content)
    out = tmp_path / "heli.json"
    assert main([str(good), str(bad), "--out", str(out), "--json", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err
    assert "bad.csv" in err and match.split(":")[0] in err
    import re
    assert re.search(re.escape(match), err)
    assert not out.exists() and not (tmp_path / "r.json").exists()


def test_the_params_file_round_trips_into_tune_evaluate_and_montecarlo(tmp_path, capsys):
    from jaxemu.cli.montecarlo import main as mc_main
    from tuning.evaluate import main as ev_main
    from tuning.identify import main as id_main
    from tuning.tune import main as tune_main
    logs = []
    for i in range(1):
        p = str(tmp_path / f"l{i}.csv")
        write_log(p, _logs(n=1, seconds=20.0, jitter=0.0, missing=0.0)[0])
        logs.append(p)
    heli = str(tmp_path / "heli.json")
    assert id_main(logs + ["--out", heli, "--plot", str(tmp_path / "fit.png")]) == 0
    pf = load_params_file(heli)
    assert set(pf["free"]) == set(DEFAULT_FREE) and set(pf["std"]) == set(DEFAULT_FREE)
    assert {"rms_z", "rms_phi", "rms_y", "n_samples"} <= set(pf["fit"])
    assert pf["params"].k_nl == pytest.approx(float(TRUTH.k_nl), rel=0.02)
    assert (tmp_path / "fit.png").stat().st_size > 50_000
    g = str(tmp_path / "g.json")
    assert tune_main(["--mode", "feedback", "--steps", "2", "--batch", "2", "--z0", "-8", "-4",
                      "--tf", "2", "2", "--params", heli, "--spread", "identified", "--robust",
                      "mean", "--out", g, "--no-progress", "--no-report", "--scales",
                      "fixed"]) == 0
    gf = json.load(open(g))
    assert gf["config"]["model"]["params"]["k_nl"] == pytest.approx(pf["params"].k_nl)
    # a robust run's --spread restated on resume (without --robust) is no conflict
    assert tune_main(["--resume", "--out", g, "--spread", "identified", "--params", heli,
                      "--no-progress", "--no-report"]) == 0
    from tuning.config import TuneConfig      # a file from before the refusal: spread unused
    old = TuneConfig.from_dict({**gf["config"], "robust": None})
    assert old.robust is None and old.spread == "uniform"
    assert ev_main([g, "--params", heli, "--json", str(tmp_path / "e.json")]) == 0
    js = tmp_path / "mc.json"
    assert mc_main(["--n", "8", "--gains", g, "--params", heli, "--spread", "identified",
                    "--json", str(js)]) == 0
    inputs = json.load(open(js))["worst"][0]
    assert "act_b0" in inputs and "k_nl" in inputs            # the identified constants drawn
    assert mc_main(["--n", "4", "--spread", "identified"]) == 2   # needs --params


def _assert_draws_match(X, mean, s, C):
    """n draws X (n, k) against N(mean, diag(s) C diag(s)), entry by entry and relative to each
    entry's size, each within 4 standard errors: means 4 s/sqrt(n), standard deviations
    4 s / sqrt(2 n) (relative: the sample variance's 4 sqrt(2/n)), correlations
    4 (1 - rho^2)/sqrt(n)."""
    n = X.shape[0]
    assert np.all(np.abs(X.mean(0) - mean) < 4 * s / np.sqrt(n))
    sd = X.std(0, ddof=1)
    np.testing.assert_allclose(sd ** 2 / s ** 2, 1.0, rtol=0, atol=4 * np.sqrt(2 / n))
    R = np.corrcoef(X.T)
    tol = 4 * (1 - C ** 2) / np.sqrt(n)
    off = ~np.eye(len(s), dtype=bool)
    assert np.all(np.abs(R - C)[off] < tol[off]), (R, C)


def test_draws_of_the_identified_spread_have_its_mean_and_covariance(x64):
    std = {"k_nl": 2e-4, "z_w": 5e-3, "act_b0": 4.0}
    C = np.array([[1.0, 0.6, -0.3], [0.6, 1.0, 0.2], [-0.3, 0.2, 1.0]])
    pf = {"params": P0, "free": list(std), "std": std, "correlation": C.tolist()}
    sp = spread_from_file(pf)
    keys = jax.random.split(jax.random.PRNGKey(0), 100_000)
    draws = jax.vmap(lambda k: sp.draw(k, P0))(keys)
    X = np.stack([np.asarray(getattr(draws, n)) for n in std], 1)
    mean = np.array([float(getattr(P0, n)) for n in std])
    s = np.array(list(std.values()))
    _assert_draws_match(X, mean, s, C)
    # the check sees a spread without its correlations, or with a variance 5 % off
    with pytest.raises(AssertionError):
        _assert_draws_match(X, mean, s, np.eye(3))
    with pytest.raises(AssertionError):
        _assert_draws_match(X, mean, s * np.array([1.0, 1.025, 1.0]), C)
    with pytest.raises(ValueError, match="identified"):
        spread_from_file({"params": P0})


def test_synthesize_cli_and_its_bad_arguments(tmp_path):
    from tuning.identify import main
    out = tmp_path / "s.csv"
    assert main(["--synthesize", str(out), "--seconds", "2", "--rate", "25", "--theta0"]) == 0
    lg = read_log(str(out))
    assert len(lg.t) == 51 and lg.has_theta0
    assert main(["--synthesize", str(tmp_path / "x.csv"), "--seconds", "-1"]) == 2
    assert main(["--synthesize", str(tmp_path / "x.csv"), "--noise-z", "-0.1"]) == 2
    assert main([str(out)]) == 2                               # no --out
    assert main([str(out), "--out", str(tmp_path / "h.json"), "--free", "k_nl,warp"]) == 2


@pytest.mark.parametrize("argv, match", [
    (["--sigma", "-1", "0.01", "0.01"], "--sigma Z must be positive and finite"),
    (["--sigma", "0.02", "0", "0.02"], "--sigma PHI must be positive and finite"),
    (["--sigma", "0.02", "0.002", "nan"], "--sigma Y must be positive and finite"),
    (["--sigma", "0.02", "inf", "0.02"], "--sigma PHI must be positive and finite"),
    (["--segment", "0"], "--segment must be positive"),
    (["--out", "FILE/heli.json"], "--out"),
    (["--json", "FILE/r.json"], "--json"),
    (["--plot", "FILE/fit"], "--plot"),
    (["--json", "OUT"], "--json"),                       # the same file as --out
])
def test_bad_arguments_exit_2_before_the_fit_and_write_nothing(tmp_path, capsys, monkeypatch,
                                                               argv, match):
    import jaxemu.cli.identify as cli
    monkeypatch.setattr(cli, "identify", lambda *a, **k: pytest.fail("the fit ran"))
    log = tmp_path / "l.csv"
    write_log(str(log), _logs(n=1, seconds=2.0)[0])
    (tmp_path / "FILE").write_text("a regular file in the way")
    out = tmp_path / "heli.json"
    argv = [str(tmp_path / a) if a.startswith("FILE") else str(out) if a == "OUT" else a
            for a in argv]
    full = [str(log)] + (["--out", str(out)] if "--out" not in argv else []) + argv
    before = sorted(os.listdir(tmp_path))
    assert cli.main(full) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and match in err, err
    assert sorted(os.listdir(tmp_path)) == before


def test_synthesize_refuses_an_output_under_a_file(tmp_path, capsys):
    from tuning.identify import main
    (tmp_path / "FILE").write_text("x")
    assert main(["--synthesize", str(tmp_path / "FILE" / "s.csv"), "--seconds", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --synthesize") and "is a file, not a folder" in err
