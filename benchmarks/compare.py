"""This tree against an older commit, measured in one run: throughput of the user path and
of the Monte-Carlo path, and the peak memory of a long-horizon tuning run.

    python -m benchmarks.compare [--old REV] [--batches 64 4096] [--repeat 3] [--smoke]

REV (default: the last commit before the rollout engine) is checked out into a temporary git
worktree; every measurement runs in a fresh process per tree, the trees alternating, so both
see the same machine state. Rates are the best of `--rounds` processes x `--repeat` calls
after a discarded compile call (block_until_ready), in trajectory-steps per second (the
Monte-Carlo rate is the runner's own, timed over its chunk loop); peak RSS comes from getrusage of the
child process (`python -m tuning.tune --mode feedback --tf 60 60 --steps 5 --batch 256
--no-report`: a 6000-step horizon).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile

from .common import write_results

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: The last commit before the rollout engine (issue 8).
BEFORE_ENGINE = "c785424"

_RATE = r"""
import json, sys, time, jax, jax.numpy as jnp, numpy as np
import jaxemu as je
B, reps, tf = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
zr = (-200.0, -50.0) if tf >= 5 else (-1.0, -0.5)
p, g = je.paper_params(), je.default_gains("paper")
n = int(round(tf / 0.01))
r = np.random.default_rng(0)
z0 = jnp.asarray(r.uniform(*zr, B), jnp.float32)
phi0 = jnp.asarray(r.uniform(-0.6, 0.6, B), jnp.float32)

@jax.jit
def run(z0, phi0):
    tr = je.landing_trajectory(z0, phi0, jnp.full_like(z0, tf))
    e = je.tracking_errors(jax.vmap(lambda t: je.simulate(t, g, p, n_steps=n))(tr))
    return e.max_ez, e.rms_ez

def best(f):
    jax.block_until_ready(f())
    out = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter(); jax.block_until_ready(f()); out = min(out, time.perf_counter() - t0)
    return B * n / out

d = je.ScenarioDist(z0=zr, phi0=(-0.6, 0.6), tf=(tf, tf), gust_w=0.0, gust_v=0.0)
# monte_carlo times its own chunk loop (after its compile/warm-up call), chunks of B
# scenarios, at least 8 chunks or 2^15 scenarios so that a call takes long enough to time
n_mc = max(B, min(8 * B, 2**15))
mc = max(je.monte_carlo(jax.random.PRNGKey(0), n_mc, g, mode="paper", dist=d, chunk=B).info[
    "trajectory_steps_per_second"] for _ in range(reps))
print(json.dumps({"simulate": best(lambda: run(z0, phi0)), "monte_carlo": mc}))
"""

_TUNE = ["-m", "tuning.tune", "--mode", "feedback", "--tf", "60", "60", "--steps", "5",
         "--batch", "256", "--no-report", "--no-progress"]


def _worktree(rev: str) -> str:
    path = os.path.join(tempfile.mkdtemp(prefix="jaxemu-old-"), "tree")
    subprocess.run(["git", "worktree", "add", "--detach", "-q", path, rev], cwd=ROOT, check=True)
    return path


def _env(tree):
    return {**os.environ, "PYTHONPATH": tree, "JAX_PLATFORMS": "cpu"}


def _rates(tree, B, reps, tf):
    r = subprocess.run([sys.executable, "-c", _RATE, str(B), str(reps), str(tf)], cwd=tree,
                       env=_env(tree), capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def _peak_rss_gib(tree, argv) -> float:
    """Peak resident memory [GiB] of a fresh process running `python ARGV` (getrusage)."""
    code = ("import resource, runpy, sys\n"
            "sys.argv = [sys.argv[1]] + sys.argv[2:]\n"
            "try:\n    runpy.run_module(sys.argv[0], run_name='__main__', alter_sys=True)\n"
            "except SystemExit as e:\n    assert not e.code, e.code\n"
            "print('MAXRSS', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)")
    with tempfile.TemporaryDirectory() as d:
        r = subprocess.run([sys.executable, "-c", code, argv[1]] + argv[2:]
                           + ["--out", f"{d}/g.json"], cwd=tree, env=_env(tree),
                           capture_output=True, text=True)
    if r.returncode != 0 or "MAXRSS" not in r.stdout:
        raise RuntimeError(r.stderr[-2000:])
    return int(r.stdout.split("MAXRSS")[-1].split()[0]) / 2**20      # KiB on Linux


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.compare",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--old", default=BEFORE_ENGINE, help="the commit to compare against")
    ap.add_argument("--batches", type=int, nargs="+", default=[64, 4096])
    ap.add_argument("--repeat", type=int, default=5, help="timed calls per process")
    ap.add_argument("--rounds", type=int, default=3,
                    help="fresh processes per tree, alternating old/new (best kept)")
    ap.add_argument("--smoke", action="store_true", help="tiny run (CI)")
    a = ap.parse_args(argv)
    old = _worktree(a.old)
    trees = {"old": old, "new": ROOT}
    tf = 0.5 if a.smoke else 10.0
    batches = [8] if a.smoke else a.batches
    rows = []
    try:
        for B in batches:
            rates = {name: {"simulate": 0.0, "monte_carlo": 0.0} for name in trees}
            for _ in range(a.rounds):
                for name, tree in trees.items():
                    got = _rates(tree, B, a.repeat, tf)
                    rates[name] = {k: max(v, got[k]) for k, v in rates[name].items()}
            for path in ("simulate", "monte_carlo"):
                rows.append({"batch": B, "path": path, "old": rates["old"][path],
                             "new": rates["new"][path],
                             "ratio": rates["new"][path] / rates["old"][path]})
        tune = _TUNE if not a.smoke else (_TUNE[:4] + ["--tf", "1", "1", "--steps", "2", "--batch",
                                                       "2", "--z0", "-2", "-1"] + _TUNE[-2:])
        rss = {name: _peak_rss_gib(tree, tune) for name, tree in trees.items()}
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", old], cwd=ROOT)
    print(f"old = {a.old}, new = this tree; trajectory-steps/s, best of {a.rounds} processes x "
          f"{a.repeat} calls, float32, "
          f"{round(tf / 0.01)} steps, paper mode")
    print(f"{'batch':>6} {'path':>12} {'old':>10} {'new':>10} {'new/old':>8}")
    for r in rows:
        print(f"{r['batch']:>6} {r['path']:>12} {r['old']:>10.3g} {r['new']:>10.3g} "
              f"{r['ratio']:>8.3f}")
    print(f"peak RSS of `python {' '.join(tune)}`: old {rss['old']:.2f} GiB, "
          f"new {rss['new']:.2f} GiB")
    print("wrote", write_results("compare", {"old": a.old, "rows": rows, "peak_rss_gib": rss,
                                             "tune_command": " ".join(tune)}, a.smoke))
    return 0


if __name__ == "__main__":
    sys.exit(main())
