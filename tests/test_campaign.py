"""Monte-Carlo campaigns: chunk files, resumption after SIGKILL, damaged chunks, refused
directories, and 1 and 3 processes joined by jax.distributed giving identical results (2
processes: the launcher test's rerun, against an uninterrupted run)."""
import contextlib
import json
import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from conftest import run_main
from jaxemu.montecarlo import campaign as C

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV = {**os.environ, "PYTHONPATH": ROOT}
ARGS = ["--n", "48", "--seed", "5", "--chunk", "12"]


def _mc_here(args, capsys):
    """`python -m jaxemu.montecarlo ARGS` run in this process (its exit code and what it
    printed): the same main and the same compiled program as the subprocess, without a fresh
    interpreter, import and trace per call. The runs whose process matters (killed, several
    processes joined by jax.distributed, the launcher) stay subprocesses."""
    from jaxemu.cli.montecarlo import main
    return subprocess.CompletedProcess(list(args), *run_main(main, args, capsys))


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


def test_one_and_three_processes_give_identical_results(tmp_path, capsys):
    """One plain run and one 1-process campaign (both in this process), and 3 launched
    processes joined by jax.distributed (they share the 4 chunks unevenly): the same summary,
    every chunk's metrics bit for bit. A 2-process campaign is the launcher test's rerun
    below, whose summary equals a plain run's."""
    plain = _mc_here(ARGS + ["--json", str(tmp_path / "plain.json")], capsys)
    assert plain.returncode == 0, plain.stderr[-2000:]
    ref = _summary(tmp_path / "plain.json")
    one = str(tmp_path / "c1")
    r1 = _mc_here(ARGS + ["--campaign", one, "--json", str(tmp_path / "c1.json")], capsys)
    assert r1.returncode == 0, r1.stderr[-2000:]
    assert _summary(tmp_path / "c1.json") == ref
    single = _results(one)
    d, out = str(tmp_path / "c3"), str(tmp_path / "c3.json")
    r = _launch(3, ARGS + ["--campaign", d, "--json", out])
    assert r.returncode == 0, r.stderr[-3000:]
    assert _summary(out) == ref                        # summary, counts and worst: identical
    assert "[process 1] chunk" in r.stderr and "[process 2] chunk" in r.stderr  # they computed
    three = _results(d)
    for k in single:
        np.testing.assert_array_equal(three[k], single[k], err_msg=k)


def test_a_killed_campaign_resumes_and_computes_only_the_missing_chunks(tmp_path, capsys):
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
    r = _mc_here(args + ["--json", str(tmp_path / "resumed.json")], capsys)
    assert r.returncode == 0, r.stderr[-2000:]
    for k in range(12):
        said = "present, skipped" if k in done else "computed"
        assert f"chunk {k}: {said}" in r.stderr, (k, r.stderr[-2000:])
    full = _mc_here(["--n", "1200", "--seed", "2", "--chunk", "100", "--json",
                     str(tmp_path / "full.json")], capsys)
    assert full.returncode == 0
    assert _summary(tmp_path / "resumed.json") == _summary(tmp_path / "full.json")


def test_damaged_chunks_are_detected_and_recomputed(tmp_path, capsys):
    """Chunk 1 with a flipped byte, chunk 2 truncated, chunk 3 a valid file of chunk 0."""
    d = str(tmp_path / "camp")
    assert _mc_here(ARGS + ["--campaign", d, "--json", str(tmp_path / "a.json")],
                    capsys).returncode == 0
    before = _results(d)
    raw = open(C.chunk_path(d, 1), "rb").read()
    i = len(raw) // 2
    open(C.chunk_path(d, 1), "wb").write(raw[:i] + bytes([raw[i] ^ 0xFF]) + raw[i + 1:])
    raw = open(C.chunk_path(d, 2), "rb").read()
    open(C.chunk_path(d, 2), "wb").write(raw[: len(raw) // 3])
    open(C.chunk_path(d, 3), "wb").write(open(C.chunk_path(d, 0), "rb").read())
    for k in (1, 2, 3):
        assert C.read_chunk(C.chunk_path(d, k), 12 * k, 12) is None
    with pytest.warns(C.CampaignWarning) as caught:
        r = _mc_here(ARGS + ["--campaign", d, "--json", str(tmp_path / "b.json")], capsys)
    assert r.returncode == 0
    assert "chunk 0: present, skipped" in r.stderr
    for k in (1, 2, 3):
        assert f"chunk {k}: damaged, recomputing" in r.stderr
    # one CampaignWarning per damaged chunk, naming its file (in a subprocess they are
    # printed to stderr; in this process pytest records them)
    said = [str(w.message) for w in caught if issubclass(w.category, C.CampaignWarning)]
    for k in (1, 2, 3):
        assert any(C.chunk_path(d, k) in m for m in said), (k, said)
    for k, v in _results(d).items():
        np.testing.assert_array_equal(v, before[k])
    assert _summary(tmp_path / "a.json") == _summary(tmp_path / "b.json")


def test_a_directory_made_with_other_arguments_is_refused(tmp_path, capsys):
    d = str(tmp_path / "camp")
    assert _mc_here(ARGS + ["--campaign", d], capsys).returncode == 0
    for other in (["--n", "48", "--seed", "6", "--chunk", "12"],
                  ["--n", "48", "--seed", "5", "--chunk", "8"],
                  ["--n", "48", "--seed", "5", "--chunk", "12", "--mode", "paper"]):
        r = _mc_here(other + ["--campaign", d, "--json", str(tmp_path / "x.json")], capsys)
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
    # a subprocess: were the check to come after jax.distributed.initialize, it must not
    # start a coordinator in the test process
    r = subprocess.run([sys.executable, "-m", "jaxemu.montecarlo", "--n", "8", "--coordinator",
                        "127.0.0.1:1", "--num-processes", "2", "--process-id", "0"], cwd=ROOT,
                       env=ENV, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "--campaign" in r.stderr


# ------------------------------------------------ end to end: adapt, divert, drift, launcher

def _gains_file(path, options, gains=None):
    import jaxemu as je
    from jaxemu.io.gainsfile import write_gains_file
    write_gains_file(str(path), "feedback", gains or je.default_gains("feedback"), options)
    return str(path)


SPACECRAFT = {"reference": "spacecraft", "inversion": "coupled"}


def test_monte_carlo_with_an_adaptive_gains_file_records_and_flies_its_adaptation(tmp_path):
    from jaxemu.cli.montecarlo import main
    opts = {**SPACECRAFT, "adapt": "parameters", "adapt_gains": {"tau_forget": 3.0}}
    g = _gains_file(tmp_path / "g.json", opts)
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["--n", "6", "--seed", "1", "--gains", g, "--json", str(a)]) == 0
    assert main(["--n", "6", "--seed", "1", "--gains", g, "--adapt", "none",
                 "--json", str(b)]) == 0
    ra, rb = json.load(open(a)), json.load(open(b))
    assert ra["options"] == opts                                 # the file's, recorded
    assert rb["options"] == {**opts, "adapt": "none"}            # overridden, numbers kept
    # the same scenarios and plants, estimated online in the first run only: with the
    # estimates the heave error halves (rms e_z 0.018 m against 0.037 m on these 6)
    assert ra["summary"]["count"]["n"] == rb["summary"]["count"]["n"] == 6
    assert ra["summary"]["rms_ez"]["mean"] < 0.75 * rb["summary"]["rms_ez"]["mean"]


def test_a_campaign_records_divert_adapt_and_drift_and_refuses_another_gains_file(tmp_path,
                                                                                  capsys):
    from jaxemu.cli.montecarlo import main
    g = _gains_file(tmp_path / "g.json", SPACECRAFT)
    d = str(tmp_path / "camp")
    args = ["--n", "8", "--seed", "3", "--chunk", "4", "--scenario", "divert", "--drift",
            "--drift-sag", "0.1", "--adapt", "disturbance"]
    assert main(args + ["--gains", g, "--campaign", d, "--json", str(tmp_path / "c.json")]) == 0
    man = json.load(open(os.path.join(d, C.MANIFEST)))
    cfg = man["config"]
    assert cfg["scenario"] == "divert" and cfg["drift"] == {"c_atm": 0.05, "sag": 0.1}
    assert cfg["options"] == {**SPACECRAFT, "adapt": "disturbance"}
    assert man["chunks"] == 2
    # the same as one plain Monte-Carlo run with these options
    assert main(args + ["--gains", g, "--json", str(tmp_path / "p.json")]) == 0
    camp, plain = json.load(open(tmp_path / "c.json")), json.load(open(tmp_path / "p.json"))
    assert camp["summary"] == plain["summary"] and camp["worst"] == plain["worst"]
    assert "landing_miss_y" in camp["summary"]
    assert camp["options"] == cfg["options"] and camp["drift"] == cfg["drift"]
    assert camp["scenario"] == "divert"
    # rerun: nothing computed
    capsys.readouterr()
    assert main(args + ["--gains", g, "--campaign", d]) == 0
    err = capsys.readouterr().err
    assert "chunk 0: present, skipped" in err and "chunk 1: present, skipped" in err
    # another gains file (other gains, or the same gains with other options): refused
    chunks = {k: open(C.chunk_path(d, k), "rb").read() for k in range(2)}
    import jaxemu as je
    other = je.default_gains("feedback")._replace(k_coll=0.12)
    for name, path, field in [
            ("gains", _gains_file(tmp_path / "g2.json", SPACECRAFT, other), "gains"),
            ("options", _gains_file(tmp_path / "g3.json", {**SPACECRAFT, "saturate": False}),
             "options")]:
        out = tmp_path / f"x_{name}.json"
        assert main(args + ["--gains", path, "--campaign", d, "--json", str(out)]) == 2, name
        err = capsys.readouterr().err
        assert "other arguments" in err and f"differ: {field})" in err, err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
        assert not out.exists()
    assert json.load(open(os.path.join(d, C.MANIFEST))) == man
    assert {k: open(C.chunk_path(d, k), "rb").read() for k in range(2)} == chunks
    assert sorted(os.listdir(d)) == [C.MANIFEST, "chunk-000000.npz", "chunk-000001.npz"]


KILL_ARGS = ["--n", "768", "--seed", "7", "--chunk", "12"]     # 64 chunks, 32 a process
STOP_S = 20.0          # how long the launcher may take to stop the others after one dies
GRACE = "1"            # its --grace (default 5 s): the survivor gets SIGKILL 1 s after SIGTERM


def _workers(launcher: int) -> dict:
    """{process id: pid} of the launcher's children, by their $JAXEMU_PROCESS_ID (/proc)."""
    out = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                if int(f.read().rsplit(")", 1)[1].split()[1]) != launcher:
                    continue
            with open(f"/proc/{d}/environ", "rb") as f:
                env = dict(e.split(b"=", 1) for e in f.read().split(b"\0") if b"=" in e)
        except (OSError, ValueError, IndexError):
            continue
        if b"JAXEMU_PROCESS_ID" in env:
            out[int(env[b"JAXEMU_PROCESS_ID"])] = int(d)
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_the_launcher_stops_the_others_when_one_dies_and_a_rerun_completes_identically(
        tmp_path, capsys):
    """A 2-process launcher campaign whose process 1 is SIGKILLed once its first chunk file is
    written (process 0 then waits for process 1's other 31): the launcher stops process 0
    and exits non-zero within STOP_S, writing no summary; rerunning the same command computes
    only the missing chunks and ends with the summary of an uninterrupted run."""
    if not os.path.isdir("/proc/self"):
        pytest.skip("finds the launcher's processes in /proc")
    d = str(tmp_path / "camp")
    p = subprocess.Popen([sys.executable, "-m", "jaxemu.launch", "--processes", "2",
                          "--grace", GRACE, "--", "montecarlo", *KILL_ARGS, "--campaign", d,
                          "--json", str(tmp_path / "killed.json")], cwd=ROOT, env=ENV,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    w = {}
    try:
        deadline = time.time() + 240
        while time.time() < deadline and len(w) < 2 and p.poll() is None:
            w = _workers(p.pid)
            time.sleep(0.01)
        assert len(w) == 2, w
        while time.time() < deadline and not os.path.exists(C.chunk_path(d, 1)):
            time.sleep(0.002)
        assert p.poll() is None and _alive(w[0]) and _alive(w[1])
        os.kill(w[1], signal.SIGKILL)
        t_kill = time.time()
        try:
            rc = p.wait(timeout=STOP_S)
        except subprocess.TimeoutExpired:
            rc = None
        seconds = time.time() - t_kill
        survivor = _alive(w[0])
    finally:                                # leave nothing running, whatever happened
        if p.poll() is None:
            p.kill()
            p.wait()
        for pid in w.values():
            if _alive(pid):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
    assert not (tmp_path / "killed.json").exists()      # no summary of a partial campaign
    done = [i for i in range(64) if C.read_chunk(C.chunk_path(d, i), 12 * i, 12) is not None]
    assert 1 in done                                # written before the kill
    assert len(done) < 64          # process 1 died mid-way (31 chunks to go: ~1 s of work)
    # the rerun computes the missing chunks only, and gives the uninterrupted run's summary
    r = _launch(2, KILL_ARGS + ["--campaign", d, "--json", str(tmp_path / "rerun.json")])
    assert r.returncode == 0, r.stderr[-3000:]
    for i in range(64):
        said = "present, skipped" if i in done else "computed"
        assert f"chunk {i}: {said}" in r.stderr, (i, r.stderr[-3000:])
    plain = _mc_here(KILL_ARGS + ["--json", str(tmp_path / "plain.json")], capsys)
    assert plain.returncode == 0, plain.stderr[-2000:]
    assert _summary(tmp_path / "rerun.json") == _summary(tmp_path / "plain.json")
    # the launcher stops the survivor promptly (SIGKILL after its grace) and exits non-zero
    if rc is None:
        raise AssertionError(f"the launcher still ran {seconds:.0f} s after process 1 died "
                       f"(process 0 alive: {survivor})")
    assert rc != 0 and not survivor                  # process 0 stopped, not left behind
    # within its --grace of 1 s (a launcher ignoring it would take its default 5 s when the
    # survivor holds on to SIGTERM, as jax.distributed's runtime does)
    assert seconds < 4.5, seconds
