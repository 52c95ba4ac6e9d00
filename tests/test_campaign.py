"""Monte-Carlo campaigns: chunk files, resumption after SIGKILL, damaged chunks, refused
directories, and 1, 2 and 4 processes joined by jax.distributed giving identical results."""
import json
import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from jaxemu.montecarlo import campaign as C

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV = {**os.environ, "PYTHONPATH": ROOT}
ARGS = ["--n", "48", "--seed", "5", "--chunk", "12"]


def _mc(args, **kw):
    return subprocess.run([sys.executable, "-m", "jaxemu.montecarlo", *args], cwd=ROOT,
                          env=ENV, capture_output=True, text=True, timeout=300, **kw)


def _launch(n, args):
    return subprocess.run([sys.executable, "-m", "jaxemu.launch", "--processes", str(n), "--",
                           "montecarlo", *args], cwd=ROOT, env=ENV, capture_output=True,
                          text=True, timeout=600)


def _results(d, n=48, chunk=12):
    man = json.load(open(os.path.join(d, C.MANIFEST)))
    parts = [C.read_chunk(C.chunk_path(d, k), k * chunk, min(chunk, n - k * chunk))
             for k in range(man["chunks"])]
    assert all(p is not None for p in parts)
    return {k: np.concatenate([p[0][k] for p in parts]) for k in parts[0][0]}


def _summary(path):
    d = json.load(open(path))
    return d["summary"], d["worst"]


def test_one_two_and_four_processes_give_identical_results(tmp_path):
    plain = _mc(ARGS + ["--json", str(tmp_path / "plain.json")])
    assert plain.returncode == 0, plain.stderr[-2000:]
    ref = _summary(tmp_path / "plain.json")
    metrics = {}
    for n in (1, 2, 4):
        d, out = str(tmp_path / f"c{n}"), str(tmp_path / f"c{n}.json")
        r = _launch(n, ARGS + ["--campaign", d, "--json", out])
        assert r.returncode == 0, r.stderr[-3000:]
        assert _summary(out) == ref, n                 # summary, counts and worst: identical
        metrics[n] = _results(d)
        if n > 1:
            assert f"[process {n - 1}] chunk" in r.stderr       # the others did compute
    for n in (2, 4):
        for k in metrics[1]:
            np.testing.assert_array_equal(metrics[n][k], metrics[1][k], err_msg=k)


def test_a_killed_campaign_resumes_and_computes_only_the_missing_chunks(tmp_path):
    d = str(tmp_path / "camp")
    args = ["--n", "1200", "--seed", "2", "--chunk", "100", "--campaign", d]
    p = subprocess.Popen([sys.executable, "-m", "jaxemu.montecarlo", *args], cwd=ROOT, env=ENV,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while time.time() < deadline and not os.path.exists(C.chunk_path(d, 1)):
        time.sleep(0.01)
    p.send_signal(signal.SIGKILL)
    p.wait()
    done = [k for k in range(12) if C.read_chunk(C.chunk_path(d, k), k * 100, 100)]
    assert 2 <= len(done) < 12, done
    r = _mc(args + ["--json", str(tmp_path / "resumed.json")])
    assert r.returncode == 0, r.stderr[-2000:]
    for k in range(12):
        said = "present, skipped" if k in done else "computed"
        assert f"chunk {k}: {said}" in r.stderr, (k, r.stderr[-2000:])
    full = _mc(["--n", "1200", "--seed", "2", "--chunk", "100", "--json",
                str(tmp_path / "full.json")])
    assert full.returncode == 0
    assert _summary(tmp_path / "resumed.json") == _summary(tmp_path / "full.json")


def test_damaged_chunks_are_detected_and_recomputed(tmp_path):
    """Chunk 1 with a flipped byte, chunk 2 truncated, chunk 3 a valid file of chunk 0."""
    d = str(tmp_path / "camp")
    assert _mc(ARGS + ["--campaign", d, "--json", str(tmp_path / "a.json")]).returncode == 0
    before = _results(d)
    raw = open(C.chunk_path(d, 1), "rb").read()
    i = len(raw) // 2
    open(C.chunk_path(d, 1), "wb").write(raw[:i] + bytes([raw[i] ^ 0xFF]) + raw[i + 1:])
    raw = open(C.chunk_path(d, 2), "rb").read()
    open(C.chunk_path(d, 2), "wb").write(raw[: len(raw) // 3])
    open(C.chunk_path(d, 3), "wb").write(open(C.chunk_path(d, 0), "rb").read())
    for k in (1, 2, 3):
        assert C.read_chunk(C.chunk_path(d, k), 12 * k, 12) is None
    r = _mc(ARGS + ["--campaign", d, "--json", str(tmp_path / "b.json")])
    assert r.returncode == 0
    assert "chunk 0: present, skipped" in r.stderr
    for k in (1, 2, 3):
        assert f"chunk {k}: damaged, recomputing" in r.stderr
    assert "CampaignWarning" in r.stderr
    for k, v in _results(d).items():
        np.testing.assert_array_equal(v, before[k])
    assert _summary(tmp_path / "a.json") == _summary(tmp_path / "b.json")


def test_a_directory_made_with_other_arguments_is_refused(tmp_path):
    d = str(tmp_path / "camp")
    assert _mc(ARGS + ["--campaign", d]).returncode == 0
    for other in (["--n", "48", "--seed", "6", "--chunk", "12"],
                  ["--n", "48", "--seed", "5", "--chunk", "8"],
                  ["--n", "48", "--seed", "5", "--chunk", "12", "--mode", "paper"]):
        r = _mc(other + ["--campaign", d, "--json", str(tmp_path / "x.json")])
        assert r.returncode == 2 and "other arguments" in r.stderr
        assert not (tmp_path / "x.json").exists()


def test_the_chunk_file_round_trips_with_its_checksum(tmp_path):
    path = str(tmp_path / "chunk-000003.npz")
    m = {"max_ez": np.arange(5, dtype=np.float32), "diverged": np.zeros(5, bool)}
    i = {"z0": -np.arange(5.0)}
    C.write_chunk(path, 30, m, i)
    got = C.read_chunk(path, 30, 5)
    np.testing.assert_array_equal(got[0]["max_ez"], m["max_ez"])
    assert C.read_chunk(path, 35, 5) is None and C.read_chunk(path, 30, 4) is None
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".tmp")]


@pytest.mark.parametrize("argv", [["--processes", "0", "--", "montecarlo", "--n", "4"],
                                  ["--processes", "2", "--", "tune"],
                                  ["--processes", "2", "--", "montecarlo", "--n", "4"],
                                  ["--processes", "2"]])
def test_launcher_bad_arguments_exit_2(argv):
    from jaxemu.launch import main
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
    assert rc == 2


def test_several_processes_need_a_campaign(tmp_path):
    r = _mc(["--n", "8", "--coordinator", "127.0.0.1:1", "--num-processes", "2",
             "--process-id", "0"])
    assert r.returncode == 2 and "--campaign" in r.stderr
