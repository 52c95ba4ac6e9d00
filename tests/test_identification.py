"""Identification from flight logs (docs/model.md section 12): recovery of constants 20 % off the
defaults, honest sigmas, the identifiability report, strict logs, the params file everywhere,
and the identified spread."""
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from jaxemu.analysis.excitation import Excitation, synthesize_flight
from jaxemu.io.flightlog import FlightLogError, read_log, write_log
from jaxemu.analysis.identification import DEFAULT_FREE, identify, output_error, prepare_segments
from jaxemu.io.paramsfile import load_params_file, write_params_file
from jaxemu.scenarios.spread import spread_from_file

P0 = je.paper_params()
OFF = {"act_a1": 1.2, "act_a0": 0.8, "act_b0": 0.85, "k_nl": 1.2, "z_w": 0.8, "y_v": 1.2,
       "k12": 0.8, "k13": 1.2}
TRUTH = P0.replace(**{k: getattr(P0, k) * v for k, v in OFF.items()})
STRONG = Excitation(coll_prbs=0.03, chirp_amp=0.02, roll_prbs=0.02)


def _logs(theta0=False, n=2, seconds=30.0, jitter=0.3, missing=0.05, truth=TRUTH):
    logs = []
    for i in range(n):
        lg = synthesize_flight(truth, seconds=seconds, key=jax.random.PRNGKey(10 + i),
                               theta0=theta0, jitter=jitter, excitation=STRONG)
        rng = np.random.default_rng(i)
        for k in ("z", "phi", "y"):
            getattr(lg, k)[rng.random(len(lg.t)) < missing] = np.nan
        logs.append(lg)
    return logs


@pytest.mark.parametrize("theta0", [False, True])
def test_recovers_constants_20_percent_off_the_defaults(theta0):
    """Two 30 s logs, a non-uniform time base, 5 % of the measured cells missing."""
    logs = _logs(theta0)
    assert np.ptp(np.diff(logs[0].t)) > 0.005 and np.isnan(logs[0].z).any()
    r = identify(logs, P0)
    for n in DEFAULT_FREE:
        est, tr = float(getattr(r.params, n)), float(getattr(TRUTH, n))
        tol = 0.05 if (n.startswith("act_") and not theta0) else 0.02
        assert abs(est / tr - 1) <= tol, (n, est, tr)
        assert abs(est - tr) <= 3.5 * r.std[n], (n, est, tr, r.std[n])
    assert r.fit["rms_z"] <= 1.5 * 0.02
    assert all(r.identifiable) and 0.8 < r.residual_sigma < 1.2
    np.testing.assert_allclose(np.diag(r.correlation), 1.0, rtol=1e-9)
    assert ("rms_theta0" in r.fit) == theta0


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
    loss = jax.jit(lambda u: jnp.sum(output_error(u, xi, seg, P0, DEFAULT_FREE, sig, 1e3) ** 2))
    u0 = jnp.full(8, 0.05)
    g = jax.grad(loss)(u0)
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
                      "mean", "--out", g, "--no-progress", "--no-report"]) == 0
    gf = json.load(open(g))
    assert gf["config"]["model"]["params"]["k_nl"] == pytest.approx(pf["params"].k_nl)
    assert ev_main([g, "--params", heli, "--json", str(tmp_path / "e.json")]) == 0
    js = tmp_path / "mc.json"
    assert mc_main(["--n", "8", "--gains", g, "--params", heli, "--spread", "identified",
                    "--json", str(js)]) == 0
    inputs = json.load(open(js))["worst"][0]
    assert "act_b0" in inputs and "k_nl" in inputs            # the identified constants drawn
    assert mc_main(["--n", "4", "--spread", "identified"]) == 2   # needs --params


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
    cov = np.outer(s, s) * C
    se = s / np.sqrt(1e5)
    assert np.all(np.abs(X.mean(0) - mean) < 4 * se)
    np.testing.assert_allclose(np.cov(X.T), cov, rtol=0, atol=4 * np.outer(s, s).max() / 316)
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
