"""The benchmark peers agree with jaxemu, and every benchmark runs in its smoke mode."""
import json
import re
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

import jaxemu as je
from benchmarks.peers import simulate_numpy, simulate_scipy
from conftest import GC_THRESHOLDS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize("mode", je.MODES)
def test_numpy_peer_agrees_with_jaxemu_to_1e9_m(x64, params, mode):
    z0 = np.array([-150.0, -75.0, -40.0])
    phi0 = np.array([np.pi / 10, np.pi / 5, -0.3])
    g = je.default_gains(mode)._replace(d=0.002, d1=0.05)
    peer = simulate_numpy(z0, phi0, 10.0, g, params, mode=mode)
    e = je.tracking_errors(je.simulate(je.landing_trajectory(z0, phi0, 10.0), g, params,
                                       mode=mode))
    np.testing.assert_allclose(peer["max_ez"], e.max_ez, rtol=0, atol=1e-9)
    np.testing.assert_allclose(peer["rms_ez"], e.rms_ez, rtol=0, atol=1e-9)
    np.testing.assert_allclose(peer["max_ephi"], e.max_ephi, rtol=0, atol=1e-11)


def test_scipy_peer_agrees_with_jaxemu(x64, params):
    g = je.default_gains("feedback")
    peer = simulate_scipy(-30.0, 0.3, 3.0, g, params, mode="feedback")
    e = je.tracking_errors(je.simulate(je.landing_trajectory(-30.0, 0.3, 3.0), g, params,
                                       mode="feedback"))
    assert float(peer["max_ez"]) == pytest.approx(float(e.max_ez), rel=1e-5)


SMOKE = ["throughput", "gradient", "memory", "compile", "nelder_mead", "simulate3d", "learned"]

# The smoke modes in one interpreter, one after the other: each benchmark's main(["--smoke"])
# as `python -m benchmarks.NAME --smoke` runs it, its return code (or its traceback) recorded.
# One process instead of seven saves six interpreter starts and jaxemu imports; the benchmarks
# that measure in a fresh process (compile, memory) still start their own children.
_SMOKE_SCRIPT = r"""
import importlib, json, sys, traceback
out = {}
for name in sys.argv[1:]:
    try:
        rc = importlib.import_module("benchmarks." + name).main(["--smoke"])
        out[name] = {"rc": rc, "error": ""}
    except SystemExit as e:
        out[name] = {"rc": e.code, "error": ""}
    except BaseException:
        out[name] = {"rc": 1, "error": traceback.format_exc()}
print("SMOKE " + json.dumps(out), flush=True)
import os
os._exit(0)      # what is left is freeing the compiled programs (measured 1.0 s): not waited for
"""


@pytest.fixture(scope="module")
def smoke_runs():
    for name in SMOKE:                       # nothing left over from an earlier run counts
        path = os.path.join(ROOT, "benchmarks", "results", f"{name}_smoke.json")
        if os.path.exists(path):
            os.remove(path)
    # the collector as in the test processes (conftest.GC_THRESHOLDS): 43.6 -> 39.8 s alone
    script = f"import gc; gc.set_threshold(*{GC_THRESHOLDS!r})\n" + _SMOKE_SCRIPT
    r = subprocess.run([sys.executable, "-c", script, *SMOKE], cwd=ROOT,
                       capture_output=True, text=True, timeout=900,
                       env={**os.environ, "PYTHONPATH": ROOT})
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("SMOKE ")]
    assert r.returncode == 0 and lines, r.stderr[-3000:]
    return json.loads(lines[-1][len("SMOKE "):]), r.stderr


@pytest.mark.parametrize("name", SMOKE)
def test_benchmark_smoke_mode_runs(name, smoke_runs):
    runs, err = smoke_runs
    assert runs[name]["rc"] == 0, runs[name]["error"] or err[-3000:]
    out = os.path.join(ROOT, "benchmarks", "results", f"{name}_smoke.json")
    d = json.load(open(out))
    assert "machine" in d


@pytest.mark.parametrize("name, argv, match", [
    ("memory", ["--tuning-loss", "--smoke"], "--tuning-loss has no smoke mode"),
    ("simulate3d", ["--elementwise", "--smoke"], "--elementwise has no smoke mode"),
    ("simulate3d", ["--aot", "--smoke"], "--aot has no smoke mode"),
    ("simulate3d", ["--batches", "0"], "--batches: every batch must be >= 1"),
])
def test_benchmark_modes_without_a_smoke_run_refuse_it_before_anything_runs(
        monkeypatch, capsys, name, argv, match):
    """Exit 2 with the message; what would measure or write is replaced by a tripwire, so a
    refusal gone fails here without running the benchmark or overwriting its results."""
    import importlib
    mod = importlib.import_module(f"benchmarks.{name}")

    def tripwire(*a, **k):
        raise AssertionError(f"benchmarks.{name} {argv} ran instead of refusing")

    for attr in ("write_results", "rates", "elementwise", "aot", "_tuning_loss_table", "one"):
        if hasattr(mod, attr):
            monkeypatch.setattr(mod, attr, tripwire)
    monkeypatch.setattr(subprocess, "run", tripwire)
    with pytest.raises(SystemExit) as e:
        mod.main(argv)
    assert e.value.code == 2 and match in capsys.readouterr().err


def test_cases_csvs_hold_their_ranges(tmp_path):
    """`benchmarks.cases3d`: the random 3-D landings are feasible and in the default ranges; the
    paper-setting ones (`--paper`) in theirs, with tf 10 s; the two kinds together refused."""
    import csv
    import math
    from benchmarks import cases3d
    assert cases3d.main(["--n", "50", "--out", str(tmp_path / "a.csv")]) == 0
    assert cases3d.main(["--paper", "--n", "50", "--out", str(tmp_path / "p.csv")]) == 0
    rows = list(csv.DictReader(open(tmp_path / "a.csv")))
    assert len(rows) == 50 and list(rows[0]) == ["z0", "phi0", "pitch0", "tf"]
    for r in rows:
        z0, tf = float(r["z0"]), float(r["tf"])
        assert -300 <= z0 <= -30 and 8 <= tf <= 20 and 6 * abs(z0) / tf**2 <= 12
        assert max(abs(float(r["phi0"])), abs(float(r["pitch0"]))) <= math.pi / 5
    rows = list(csv.DictReader(open(tmp_path / "p.csv")))
    assert len(rows) == 50 and list(rows[0]) == ["z0", "phi0", "tf"]
    assert all(-200 <= float(r["z0"]) <= -50 and abs(float(r["phi0"])) <= 0.6
               and float(r["tf"]) == 10 for r in rows)
    assert len({r["z0"] for r in rows}) == 50                     # drawn, not one repeated row
    with pytest.raises(SystemExit) as e:
        cases3d.main(["--paper", "--diverts", "edges", "--out", str(tmp_path / "x.csv")])
    assert e.value.code == 2 and not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("argv, match", [
    (["nofile.json"], "cannot read gains file"),
    (["G", "--n", "-1"], r"catch_up must be an int of steps in \[0, 100\]"),
    (["G", "--limit", "0"], "--limit must be >= 1"),
    (["G3"], "is a 3-D gains file: the sweep is planar"),
    (["GD"], "was tuned on divert scenarios: the sweep flies landings"),
])
def test_the_catch_up_sweep_refuses_bad_input_before_flying(tmp_path, capsys, argv, match):
    from benchmarks import catchup
    from jaxemu.io.gainsfile import write_gains_file
    write_gains_file(str(tmp_path / "G"), "feedback", je.default_gains("feedback"), {})
    write_gains_file(str(tmp_path / "G3"), "feedback", je.default_gains_3d("feedback"), {})
    import json
    d = json.loads((tmp_path / "G").read_text())
    d["scenario"] = {"kind": "divert", "ranges": {}}
    (tmp_path / "GD").write_text(json.dumps(d))
    argv = [str(tmp_path / a) if a in ("G", "G3", "GD") else a for a in argv]
    with pytest.raises(SystemExit) as e:
        catchup.main(argv)
    assert e.value.code == 2 and re.search(match, capsys.readouterr().err)
