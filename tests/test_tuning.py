import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from jaxemu.io import gainsfile
from tuning import batches, evaluate, optim
from tuning.batches import Ranges
from tuning.loss import LossConfig, batch_loss
from tuning.tune import TuneConfig, main, tune

from conftest import run_main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = Ranges(z0=(-25.0, -10.0), phi0=(-0.4, 0.4), tf=(3.0, 3.0))
# The small tuning runs share one problem: paper mode, 4 landings of SMALL, the coupled
# inversion (the command line's default), so that the in-process runs and the command-line
# runs (SMALL_ARGV, also in a subprocess, served by the per-run compile cache) compile the
# same value-and-grad and curvature programs once.
SMALL_OPTIONS = {"inversion": "coupled"}
SMALL_ARGV = ["--batch", "4", "--z0", "-25", "-10", "--phi0", "-0.4", "0.4", "--tf", "3", "3",
              "--seed", "3"]


def _cfg(**kw):
    base = dict(mode="paper", steps=6, batch=4, ranges=SMALL, checkpoint_every=2, seed=3,
                options=SMALL_OPTIONS)
    base.update(kw)
    return TuneConfig(**base)


def test_random_batch_is_feasible_deterministic_and_heldout_disjoint():
    r = Ranges()
    a = batches.random_batch(jax.random.PRNGKey(1), 50, r)
    b = batches.random_batch(jax.random.PRNGKey(1), 50, r)
    z0, phi0, tf = batches.as_arrays(a)
    assert len(z0) == 50 and np.all(6 * np.abs(z0) / tf**2 <= 12 + 1e-9)
    assert np.all((z0 >= -300) & (z0 <= -30) & (tf >= 8) & (tf <= 20))
    np.testing.assert_array_equal(z0, batches.as_arrays(b)[0])
    g = batches.grid_batch(r, (3, 3, 3))
    h = batches.heldout_batch(r, g, shape=(3, 3, 3))
    G, H = np.stack(batches.as_arrays(g), 1), np.stack(batches.as_arrays(h), 1)
    assert not np.any(np.all(np.isclose(G[:, None], H[None]), -1))
    with pytest.raises(ValueError, match="no feasible landing in the ranges"):
        Ranges(z0=(-300, -290), tf=(8, 8), amax=1)
    # feasible only for |z0| <= 1.07 m of a 299 m range: rejection sampling gives up
    with pytest.raises(ValueError, match="too few feasible"):
        batches.random_batch(jax.random.PRNGKey(0), 4, Ranges(z0=(-300, -1), tf=(8, 8), amax=0.1))


@pytest.mark.parametrize("mode", je.MODES)
def test_curvature_scales_match_the_loss_curvature(x64, mode):
    b = batches.random_batch(jax.random.PRNGKey(0), 3, SMALL)
    p = je.paper_params()
    f = lambda v: batch_loss(je.Gains(*(v[i] for i in range(8))), b, p, LossConfig(), mode=mode,
                             n_steps=300, options={})[0]
    g0 = je.default_gains(mode)
    s = optim.curvature_scales(f, g0, mode)
    v0 = jnp.asarray(np.asarray(g0, float))
    i = 3 if mode != "literal" else 0
    # second difference over a tenth of the scale: H_ii (s_i / 10)^2 = L0 / 100
    e = jnp.zeros(8).at[i].set(s[i] / 10)
    second = float(f(v0 + e) + f(v0 - e) - 2 * f(v0))
    assert second == pytest.approx(float(f(v0)) / 100, rel=0.05)


def test_loss_decreases_on_a_tiny_batch(tmp_path):
    p = tune(_cfg(steps=8), str(tmp_path / "g.json"), progress=False)
    h = p["loss_history"]
    assert len(h) == 8 and h[-1] < 0.9 * _start_loss(_cfg())
    assert p["rejected_steps"] == 0


def _start_loss(cfg):
    from tuning.tune import training_batch
    tr = training_batch(cfg)
    return float(batch_loss(je.default_gains(cfg.mode), tr, je.paper_params(), cfg.loss,
                            mode=cfg.mode, n_steps=300, options=cfg.options)[0])


def test_guard_rejects_a_planted_nan_step_and_cuts_the_rate(tmp_path):
    calls = {"n": 0}

    def plant(vg):
        def wrapped(theta):
            calls["n"] += 1
            (loss, div), grad = vg(theta)
            if calls["n"] == 3:      # the 2nd proposed step
                return (loss * jnp.nan, div), grad
            return (loss, div), grad
        return wrapped

    out = str(tmp_path / "g.json")
    p = tune(_cfg(steps=5), out, progress=False, wrap_value_and_grad=plant)
    assert p["rejected_steps"] == 1
    assert all(np.isfinite(v) for v in p["gains"].values())
    assert np.isfinite(p["loss_history"]).all()
    assert p["loss_history"][1] == p["loss_history"][0]      # the rejected step kept the point
    lr = -np.asarray(p["checkpoint"]["opt_state"]["leaves"][-1])
    assert float(lr) == pytest.approx(0.5 * 0.1)


def test_guard_rejects_a_diverged_rollout(tmp_path):
    def plant(vg):
        def wrapped(theta):
            (loss, div), grad = vg(theta)
            return (loss, jnp.logical_or(div, theta[0] > -1e9)), grad   # always diverged
        return wrapped
    with pytest.raises(ValueError, match="diverged"):
        tune(_cfg(steps=2), str(tmp_path / "g.json"), progress=False, wrap_value_and_grad=plant)


@pytest.mark.parametrize("protocol", ["joint", "paper"])
def test_resume_ends_bit_for_bit_where_an_uninterrupted_run_ends(tmp_path, protocol):
    cfg = _cfg(steps=6, protocol=protocol)
    full = tune(cfg, str(tmp_path / "full.json"), progress=False)
    part = str(tmp_path / "part.json")
    tune(cfg, part, progress=False, stop_after=3)
    mid = json.load(open(part))
    assert mid["checkpoint"]["step"] == 3 and not mid["checkpoint"]["done"]
    resumed = tune(cfg, part, progress=False, resume=True)
    assert resumed["gains"] == full["gains"]
    assert resumed["loss_history"] == full["loss_history"]
    assert resumed["checkpoint"]["opt_state"] == full["checkpoint"]["opt_state"]


def test_resume_refuses_another_configuration(tmp_path):
    out = str(tmp_path / "g.json")
    tune(_cfg(steps=2), out, progress=False)
    with pytest.raises(ValueError, match="different configuration"):
        tune(_cfg(steps=3), out, progress=False, resume=True)


def test_gains_file_round_trips(tmp_path):
    out = str(tmp_path / "g.json")
    p = tune(_cfg(steps=2, options={"inversion": "coupled", "saturate": True}), out,
             progress=False)
    gf = gainsfile.read_gains_file(out)
    assert gf["gains"] == je.Gains(*(p["gains"][k] for k in je.Gains._fields))
    assert gf["options"] == {"inversion": "coupled"}          # only non-defaults recorded
    assert gf["mode"] == "paper" and gf["protocol"] == "joint" and "versions" in gf
    assert TuneConfig.from_dict(gf["config"]) == _cfg(steps=2, options={"inversion": "coupled"})


@pytest.mark.parametrize("content, match", [
    ("{not json", "not valid JSON"),
    ('{"mode": "paper"}', "no 'gains'"),
    ('{"mode": "paper", "gains": {"k_coll": 1}}', "gains lack"),
    ('{"mode": "fly", "gains": ' + json.dumps(dict.fromkeys(je.Gains._fields, 0.0)) + '}', "mode"),
    ('{"mode": "paper", "options": {"warp": 1}, "gains": '
     + json.dumps(dict.fromkeys(je.Gains._fields, 0.0)) + '}', "unknown simulate option"),
])
def test_bad_gains_files(tmp_path, content, match):
    f = tmp_path / "bad.json"
    f.write_text(content)
    with pytest.raises(gainsfile.GainsFileError, match=match):
        gainsfile.read_gains_file(str(f))
    assert main_eval([str(f)]) == 2


def main_eval(argv):
    return evaluate.main(argv)


def test_evaluate_reproduces_tracking_errors_for_pure_inversion(tmp_path):
    gfile = tmp_path / "inv.json"
    gainsfile.write_json_atomic(str(gfile), {
        "gains": dict(zip(je.Gains._fields, map(float, je.default_gains("paper")))),
        "mode": "paper", "options": {"inversion": "coupled"}})
    csv = tmp_path / "cases.csv"
    csv.write_text("z0,phi0,tf\n-150,0.3141592653589793,10\n-75,0.6283185307179586,10\n-40,0,8\n")
    out = tmp_path / "res.json"
    assert evaluate.main([str(gfile), "--cases", str(csv), "--json", str(out)]) == 0
    res = json.load(open(out))
    assert [c["z0"] for c in res["cases"]] == [-150, -75, -40]
    for c in res["cases"]:
        r = je.simulate(je.landing_trajectory(c["z0"], c["phi0"], c["tf"]), je.default_gains("paper"),
                        je.paper_params(), inversion="coupled")
        e = je.tracking_errors(r)
        assert c["max_ez"] == pytest.approx(float(e.max_ez), rel=1e-4)
        assert c["rms_ephi"] == pytest.approx(float(e.rms_ephi), rel=1e-4, abs=1e-6)
        assert c["diverged"] is False
    assert res["summary"]["max_ez"] == pytest.approx(max(c["max_ez"] for c in res["cases"]))


def test_cli_help_and_a_three_step_run(tmp_path, capsys):
    # (in this process: `python -m tuning.tune --help` itself is test_package's)
    rc, out_text, _ = run_main(main, ["--help"], capsys)
    assert rc == 0 and "--protocol" in out_text and "--resume" in out_text
    out = tmp_path / "g.json"
    rc = main(["--steps", "3", *SMALL_ARGV, "--out", str(out), "--no-progress"])
    assert rc == 0
    p = json.load(open(out))
    assert len(p["loss_history"]) == 3 and "evaluation" in p
    assert (tmp_path / "g_loss.png").stat().st_size > 10_000
    assert (tmp_path / "g_worst.png").stat().st_size > 10_000


def test_fixed_scales_are_the_start_gains_and_compile_no_curvature_program(tmp_path, capsys):
    # closed form: each gain's |start value|, FALLBACK_SCALES' where a start gain is 0 (paper
    # defaults: kd_coll, ki_coll, kd_roll, ki_roll, d, d1); the curvature program's jit never
    # runs (its cache stays as it was); resume keeps the stored choice and refuses another
    from tuning import loop
    from tuning.optim import FALLBACK_SCALES
    out = str(tmp_path / "f.json")
    before = loop._hessian_diagonal._cache_size()
    assert main(["--steps", "2", *SMALL_ARGV, "--scales", "fixed", "--out", out,
                 "--no-progress", "--no-report"]) == 0
    assert loop._hessian_diagonal._cache_size() == before
    p = json.load(open(out))
    start, fb = je.default_gains("paper"), FALLBACK_SCALES["paper"]
    want = [abs(g) if g != 0 else f for g, f in zip(start, fb)]
    assert p["checkpoint"]["scales"] == pytest.approx(want, rel=1e-15)
    assert p["config"]["scales"] == "fixed"
    rc, _, err = run_main(main, ["--resume", "--out", out, "--scales", "curvature",
                                 "--no-progress"], capsys)
    assert rc == 2 and "--scales 'curvature' (stored: 'fixed')" in err
    with pytest.raises(ValueError, match="scales must be one of"):
        TuneConfig(scales="none")
    # a start tree with more than the gains (here the adaptation's numbers, whose key sorts
    # first): the fallbacks of the zero gains (d, d1) stay on those gains
    from tuning.loop import start_tree
    from tuning.optim import gain_scales
    cfg = TuneConfig(mode="feedback", options={"reference": "spacecraft", "adapt": "disturbance"})
    start = start_tree(cfg)
    paths = [jax.tree_util.keystr(k) for k, _ in jax.tree_util.tree_flatten_with_path(start)[0]]
    got = dict(zip(paths, gain_scales("feedback", start)))
    assert got["['gains'].d"] == FALLBACK_SCALES["feedback"].d == 1e-3
    assert got["['gains'].d1"] == FALLBACK_SCALES["feedback"].d1 == 0.01
    assert got["['adapt_gains']['omega_h']"] == start["adapt_gains"]["omega_h"] == 10.0


@pytest.mark.parametrize("argv", [["--mode", "fast"], ["--steps", "0"], ["--steps", "x"],
                                  ["--z0", "-10", "-50"], ["--lr", "-1"], ["--resume",
                                  "--out", "/nonexistent/g.json"]])
def test_cli_bad_arguments_exit_2(argv, capsys):
    try:
        rc = main(argv + ["--no-progress"])
    except SystemExit as e:
        rc = e.code
    assert rc == 2


@pytest.mark.parametrize("robust", ["mean", "cvar"])
def test_robust_tuning_draws_a_fresh_uncertain_batch_and_resumes_exactly(tmp_path, robust):
    from tuning.tune import robust_batch
    cfg = _cfg(mode="feedback", steps=4, robust=robust, alpha=0.5, options={})
    p = je.paper_params()
    (t1, (pl1, _)), (t2, (pl2, _)) = robust_batch(cfg, 1, p), robust_batch(cfg, 2, p)
    assert not np.array_equal(np.asarray(t1.z0), np.asarray(t2.z0))
    assert np.asarray(pl1.m_h).shape == (4,) and np.std(np.asarray(pl1.m_h)) > 0
    full = tune(cfg, str(tmp_path / "a.json"), progress=False)
    part = str(tmp_path / "b.json")
    tune(cfg, part, progress=False, stop_after=2)
    assert tune(cfg, part, progress=False, resume=True)["gains"] == full["gains"]
    assert full["config"]["loss"]["cvar_alpha"] == (0.5 if robust == "cvar" else 0.0)


def test_cvar_is_the_mean_of_the_worst_fraction():
    from tuning.loss import reduce_batch
    per = jnp.array([1.0, 5.0, 2.0, 9.0, 3.0, 7.0, 4.0, 8.0, 6.0, 10.0])
    assert float(reduce_batch(per, LossConfig(cvar_alpha=0.8))) == pytest.approx(9.5)
    assert float(reduce_batch(per, LossConfig())) == pytest.approx(5.5)
    assert float(reduce_batch(per, LossConfig(worst_p=50.0))) == pytest.approx(10.0, rel=0.06)


def test_the_peak_term_adds_the_weighted_worst_height_error(params):
    """LossConfig.peak adds peak (max|e_z| / z_scale)^2 per trajectory, max|e_z| taken here
    by NumPy from the stored rollout (not the metrics observer the loss reads)."""
    from tuning.loss import trajectory_losses
    tr = je.landing_trajectory(np.array([-20.0, -12.0]), np.array([0.3, -0.2]), 1.5)
    g = je.default_gains("feedback")
    e = je.simulate(tr, g, params, mode="feedback", observer=je.SaveMetrics())
    r = je.simulate(tr, g, params, mode="feedback")
    peak = np.max(np.abs(np.asarray(r.z_h) - np.asarray(r.z_s)), axis=1)
    base = trajectory_losses(e, LossConfig(z_scale=0.01))
    with_peak = trajectory_losses(e, LossConfig(z_scale=0.01, peak=3.0))
    np.testing.assert_allclose(np.asarray(with_peak - base), 3.0 * (peak / 0.01) ** 2,
                               rtol=1e-4)
    with pytest.raises(ValueError, match="peak must be >= 0"):
        LossConfig(peak=-1.0)


@pytest.mark.parametrize("n_steps, count, expected", [
    (256, 10 ** 6, None),                 # short horizon: never rematerialised
    (1000, 64, None),                     # a tuner's batch: 64k trajectory-steps
    (2000, 1024, None),                   # 2.048M <= 2^21
    (2048, 1024, None),                   # exactly 2^21: not above the bound
    (257, 10 ** 5, 17),                   # just over 256 steps: ceil(sqrt(257))
    (2000, 1049, 45),                     # 2.098M > 2^21: ceil(sqrt(2000)) = 45
    (100000, 1, None),                    # one long trajectory: 1e5 <= 2^21
    (100000, 256, 317),                   # the memory benchmark's row: ceil(sqrt(1e5))
])
def test_batch_loss_rematerialises_only_above_the_trajectory_step_bound(
        monkeypatch, params, n_steps, count, expected):
    """`batch_loss(checkpoint="auto")` hands `simulate` the segment of the documented rule
    (None up to REMAT_ABOVE = 2^21 trajectory-steps or 256 steps, else ceil(sqrt(n)),
    written out here), counting every trajectory of a batch of any shape; an explicit
    segment is passed through; the curvature's forward-over-forward program gets None even
    where the rule would segment. The spy stops before anything is traced."""
    import tuning.loss as tl
    seen = []

    class Stop(Exception):
        pass

    def spy(*a, checkpoint=None, **k):
        seen.append(checkpoint)
        raise Stop

    monkeypatch.setattr(tl.je, "simulate", spy)
    tr = je.landing_trajectory(np.full((1, count), -20.0), 0.0, 3.0)    # shape (1, count)
    for checkpoint in ("auto", 7):
        with pytest.raises(Stop):
            batch_loss(je.default_gains("feedback"), tr, params, LossConfig(),
                       mode="feedback", n_steps=n_steps, options={}, checkpoint=checkpoint)
    assert seen == [expected, 7]
    assert tl.REMAT_ABOVE == 2 ** 21
    if expected is not None and n_steps == 2000:   # the curvature program: never segmented
        from tuning.loop import _hashed, _hessian_diagonal
        from tuning.optim import flat
        seen.clear()
        with pytest.raises(Stop):
            _hessian_diagonal(jnp.asarray(flat(je.default_gains("feedback"))), tr, params,
                              je.as_controller(None), mode="feedback", n_steps=n_steps,
                              options=_hashed({}), loss=LossConfig())
        assert seen == [None]


def test_sigterm_leaves_a_valid_resumable_checkpoint(tmp_path):
    import signal
    import time
    out = tmp_path / "g.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tuning.tune", "--steps", "100000", *SMALL_ARGV,
         "--checkpoint-every", "5", "--out", str(out), "--no-progress", "--no-report"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONPATH": ROOT})
    deadline = time.time() + 180
    while time.time() < deadline and not out.exists():   # first checkpoint after 5 steps
        time.sleep(0.2)
    assert out.exists()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    gf = gainsfile.read_gains_file(str(out))
    step = gf["checkpoint"]["step"]
    assert 0 < step < 100000 and not gf["checkpoint"]["done"]
    cfg = TuneConfig.from_dict(gf["config"])
    p = tune(cfg, str(out), progress=False, resume=True, stop_after=1)
    assert p["checkpoint"]["step"] == step + 1 and len(p["loss_history"]) == step + 1


def test_resume_with_a_different_option_says_so(tmp_path, capsys):
    out = str(tmp_path / "g.json")
    argv = ["--steps", "2", *SMALL_ARGV, "--out", out, "--no-progress", "--no-report"]
    assert main(argv) == 0
    capsys.readouterr()
    assert main(["--resume", "--out", out, "--steps", "5", "--no-progress", "--no-report"]) == 2
    err = capsys.readouterr().err
    assert "--steps 5 (stored: 2)" in err
    # the same values, or none, are fine
    assert main(["--resume", "--out", out, "--steps", "2", "--no-progress", "--no-report"]) == 0


def test_paper_protocol_freezes_the_other_gains_with_multi_transform(tmp_path):
    p = tune(_cfg(steps=4, protocol="paper"), str(tmp_path / "g.json"), progress=False)
    from tuning.report import stage1_gains
    s1 = stage1_gains(p)
    start = je.default_gains("paper")
    assert (s1.d, s1.d1) == (start.d, start.d1)            # stage 1 trains the PID only
    final = je.Gains(*(p["gains"][k] for k in je.Gains._fields))
    assert final[:6] == pytest.approx(tuple(float(v) for v in s1[:6]), rel=1e-6)  # stage 2: D, D1


def test_adapt_tunes_its_numbers_with_their_own_scales_and_the_file_reproduces_them(tmp_path):
    from jaxemu.emulation.adaptation import TUNABLE
    from tuning.loop import split_tree, start_tree
    from tuning.optim import adaptation_scales
    from tuning.loss import merged_numeric
    opts = {"reference": "spacecraft", "inversion": "coupled", "adapt": "parameters",
            "adapt_gains": {"tau_forget": 3.0, "r_span": 0.2}}
    cfg = TuneConfig(mode="feedback", options=opts)
    start = start_tree(cfg)
    assert set(start["adapt_gains"]) == set(TUNABLE["parameters"])
    assert start["adapt_gains"]["tau_forget"] == 3.0          # from the configured options
    # scales: the adaptation numbers' own sizes, the gains' curvature scales left alone
    flat = jax.tree_util.tree_leaves(start)
    scales = adaptation_scales(start, np.full(len(flat), 1e4))
    assert sorted(scales[:3]) == sorted(start["adapt_gains"].values())
    assert np.all(scales[3:] == 1e4)
    # a tuned adapt_gains dict (the tuned fields) merges over the configured one (the rest)
    _, numeric = split_tree({**start, "adapt_gains": {**start["adapt_gains"], "p0": 0.02}})
    merged = merged_numeric(cfg.options, numeric)["adapt_gains"]
    assert merged["r_span"] == 0.2 and merged["p0"] == 0.02
    # the gains file records simulate keywords that reproduce the tuned system
    g = je.Gains(0.06, 0.035, 0.01, 1.0, 0.2, 0.5, 0.0, 0.0)
    path = tmp_path / "a.json"
    gainsfile.write_json_atomic(str(path), gainsfile.gains_payload(
        "feedback", g, {**cfg.options, "adapt_gains": merged}))
    gf = gainsfile.load_gains_file(str(path))
    traj = je.landing_trajectory(-60.0, 0.1, 6.0)
    p = je.paper_params()
    plant = p.replace(z_w=p.z_w * 1.2)
    a = je.simulate(traj, gf["gains"], plant, model=p, mode="feedback", **gf["options"])
    b = je.simulate(traj, g, plant, model=p, mode="feedback", reference="spacecraft",
                    inversion="coupled", adapt="parameters",
                    adapt_gains=je.AdaptGains(tau_forget=3.0, r_span=0.2, p0=0.02))
    np.testing.assert_array_equal(np.asarray(a.z_h), np.asarray(b.z_h))
    c = je.simulate(traj, g, plant, model=p, mode="feedback", reference="spacecraft",
                    inversion="coupled")
    assert not np.array_equal(np.asarray(a.z_h), np.asarray(c.z_h))


def test_tradeoff_cli_refuses_a_file_not_tuned_for_position(tmp_path, capsys):
    from tuning.tradeoff import main as tradeoff_main
    path = tmp_path / "g.json"
    gainsfile.write_json_atomic(str(path), gainsfile.gains_payload(
        "feedback", je.default_gains("feedback"), {"reference": "spacecraft"}))
    assert tradeoff_main([str(path)]) == 2
    assert "--track position" in capsys.readouterr().err
    assert tradeoff_main(["/nonexistent.json"]) == 2


# ------------------------------------------------------------ end to end through the CLIs

# tiny feedback runs: two landings of 1 s (6|z0|/tf^2 <= 12), the default roll range
TINY = ["--mode", "feedback", "--batch", "2", "--z0", "-2", "-1", "--tf", "1", "1",
        "--no-progress", "--scales", "fixed"]      # (no curvature program: not what is tested)
# the default feedback gains meet these (height |GM| 9.85 dB, PM 39.6 deg, Ms 1.84, DM
# 0.138 s; roll 21.4 dB, 89.9 deg, 1.15, 0.096 s), but the penalty asks 2 % to spare: its GM
# term, (9.8 * 1.02 - 9.85 dB)^2, is the one non-zero term at the start gains
MARGIN_FLAGS = ["--min-gain-margin", "9.8", "--min-phase-margin", "30", "--max-ms", "2",
                "--min-delay-margin", "0.05"]


def _control_margins(gains, loop):
    """GM [dB], PM [deg], DM [s], Ms, w_gc of a feedback loop by python-control, on the
    discrete L(z) that jaxemu.analysis.stability builds (float64)."""
    import control
    from jaxemu.analysis import stability as S
    with jax.enable_x64(True):
        L = control.tf(*S.loop_transfer_function(gains, loop, je.paper_params()), 0.01)
    gm, pm, sm, wpc, wgc, _ = control.stability_margins(L, method="frd")
    return {"gain_margin_db": 20 * np.log10(gm), "phase_margin_deg": pm,
            "delay_margin_s": np.radians(pm) / wgc, "ms": 1 / sm, "gain_crossover_rad_s": wgc}


def test_tune_cli_margin_flags_enter_the_loss_and_are_recorded_and_met(tmp_path):
    """--min-gain-margin/--min-phase-margin/--max-ms/--min-delay-margin: the penalty
    (weight 3) is in the loss by the amount python-control's height gain margin says; the
    report (here by --resume of the finished run) records the requirements and both gain
    sets' margins in the gains file, and those are python-control's and meet them."""
    pytest.importorskip("control")
    base = TINY + ["--steps", "1", "--lr", "1e-6", "--margin-weight", "3", "--no-report"]
    plain, withm = str(tmp_path / "plain.json"), str(tmp_path / "margins.json")
    assert main(base + ["--out", plain]) == 0
    assert main(base + MARGIN_FLAGS + ["--out", withm]) == 0
    a, b = json.load(open(withm)), json.load(open(plain))
    assert a["config"]["margins"] == {"min_gain_margin_db": 9.8, "min_phase_margin_deg": 30.0,
                                      "max_ms": 2.0, "min_delay_margin_s": 0.05}
    assert b["config"]["margins"] is None
    # one step of lr 1e-6 barely moves the gains: the two losses differ by the penalty
    start = je.default_gains("feedback")
    gm = _control_margins(start, "height")["gain_margin_db"]
    penalty = 3 * (9.8 * 1.02 - gm) ** 2                       # 1 dB scale, weight 3
    diff = a["loss_history"][0] - b["loss_history"][0]
    assert diff == pytest.approx(penalty, rel=0.02), (diff, penalty)    # measured -0.5 %
    # the report: the gains file records both gain sets' margins and the requirements
    assert main(["--resume", "--out", withm, "--no-progress"]) == 0
    a = json.load(open(withm))
    tuned = je.Gains(*(a["gains"][k] for k in je.Gains._fields))
    rec = a["margins"]
    assert rec["tuned"]["requirements"] == a["config"]["margins"]
    assert rec["tuned"]["met"] is True and rec["start"]["met"] is True
    for name, g in (("start", start), ("tuned", tuned)):
        for loop in ("height", "roll"):
            m, ref = rec[name]["hover"][loop], _control_margins(g, loop)
            for k, v in ref.items():                             # measured <= 3e-6
                assert m[k] == pytest.approx(v, rel=3e-5), (name, loop, k)
            assert abs(ref["gain_margin_db"]) >= 9.8 and ref["phase_margin_deg"] >= 30
            assert ref["ms"] <= 2 and ref["delay_margin_s"] >= 0.05


def test_tune_cli_adapt_records_the_option_and_its_tuned_numbers_and_evaluate_flies_them(
        tmp_path, capsys):
    from jaxemu.emulation.adaptation import DEFAULT_ADAPT, TUNABLE
    out = str(tmp_path / "adapt.json")
    assert main(TINY + ["--steps", "2", "--adapt", "disturbance", "--reference", "spacecraft",
                        "--out", out, "--no-report"]) == 0
    gf = gainsfile.load_gains_file(out)
    opts = gf["options"]
    assert opts["adapt"] == "disturbance" and gf["config"]["options"]["adapt"] == "disturbance"
    ag = opts["adapt_gains"]
    assert set(ag) == set(DEFAULT_ADAPT._fields)                # every number recorded
    for f in DEFAULT_ADAPT._fields:
        if f in TUNABLE["disturbance"]:                          # tuned: moved off the start
            assert ag[f] != pytest.approx(getattr(DEFAULT_ADAPT, f), rel=1e-3), f
        else:
            assert ag[f] == getattr(DEFAULT_ADAPT, f), f
    # evaluate flies the file's system: its tuned adaptation numbers, not the defaults
    csv = tmp_path / "cases.csv"
    csv.write_text("z0,phi0,tf\n-2,0.3,1\n-1.5,-0.5,1\n")
    res = tmp_path / "res.json"
    capsys.readouterr()
    assert evaluate.main([out, "--cases", str(csv), "--json", str(res)]) == 0
    printed = capsys.readouterr().out
    assert "'adapt': 'disturbance'" in printed
    assert "max|e_y|: lateral distance helicopter - spacecraft, not emulated" in printed
    cases = json.load(open(res))["cases"]
    assert len(cases) == 2
    p = je.paper_params()
    kw = dict(mode="feedback", inversion="coupled", reference="spacecraft")
    rel = lambda a, b: abs(a / float(b) - 1)
    for c in cases:
        traj = je.landing_trajectory(c["z0"], c["phi0"], c["tf"])
        tuned = je.tracking_errors(je.simulate(traj, gf["gains"], p, adapt="disturbance",
                                               adapt_gains=ag, **kw))
        start = je.tracking_errors(je.simulate(traj, gf["gains"], p, adapt="disturbance",
                                               **kw))
        none = je.tracking_errors(je.simulate(traj, gf["gains"], p, **kw))
        for k in ("max_ez", "rms_ez", "max_ephi", "rms_ephi"):
            # float32, a batch of 2 against one rollout: measured <= 1.6e-5 (rms_ephi, 2.3e-4
            # rad; 4e-6 while evaluate folded the gains into its program as constants)
            assert rel(c[k], getattr(tuned, k)) < 5e-5, k
        # the observers act (3e-3 off the PID alone) and the tuned bandwidths matter (7e-4
        # off the default ones) at nominal plants: above the 5e-5 of agreement
        assert rel(c["max_ephi"], none.max_ephi) > 1e-3
        assert rel(c["max_ephi"], start.max_ephi) > 2e-4
        assert c["diverged"] is False


def test_evaluate_cases_makes_simulates_eager_checks_before_its_jit():
    """evaluate_cases takes gains, params and the network as arguments of one compiled program
    (traced, so `simulate`'s checks of concrete values cannot see them): the same refusals
    come from evaluate_cases itself, before anything is compiled."""
    from tuning.evaluate import evaluate_cases
    cases = je.landing_trajectory(np.array([-20.0]), np.array([0.1]), np.array([2.0]))
    bad = je.default_gains("feedback")._replace(k_coll=float("nan"))
    with pytest.raises(ValueError, match="gains"):
        evaluate_cases(bad, cases, mode="feedback", options={})
    with pytest.raises(ValueError, match="m_h"):
        evaluate_cases(je.default_gains("feedback"), cases, mode="feedback", options={},
                       params=je.paper_params().replace(m_h=-1.0))
    net = je.LearnedFeedforward.planar(je.paper_params(), key=0)      # untrained: still refused
    cases3 = je.landing_trajectory_3d(np.array([-20.0]), np.array([0.1]), np.array([0.1]),
                                      np.array([2.0]))
    with pytest.raises(ValueError, match="a network for the planar layer .* a 3-D scenario"):
        evaluate_cases(je.default_gains_3d("feedback"), cases3, mode="feedback",
                       options={"learned": net})
