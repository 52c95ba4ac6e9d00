"""Local launcher: N processes of a jaxemu command on this machine, joined by
jax.distributed (for tests and many-core machines; on a cluster use SLURM's `srun` or one
command per host, see docs/campaigns.md).

    python -m jaxemu.launch --processes N [--port P] [--grace S] -- montecarlo ARGS...

Process i runs `python -m jaxemu.montecarlo ARGS` with $JAXEMU_COORDINATOR=127.0.0.1:P,
$JAXEMU_NUM_PROCESSES=N and $JAXEMU_PROCESS_ID=i. Process 0's output passes through; the
others' lines are prefixed with "[process i]" on stderr. Exit status: the first non-zero one
of the processes (0 if all succeed); one failing stops the others (SIGTERM, then SIGKILL
after --grace S seconds, 0..3600, default 5), as do Ctrl-C and SIGTERM. No collective is
needed: the processes share their work through the campaign directory.
"""
from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import threading
import time

__all__ = ["main", "COMMANDS"]

COMMANDS = {"montecarlo": "jaxemu.montecarlo"}


#: Seconds the others get after SIGTERM before SIGKILL (jax.distributed's runtime catches
#: SIGTERM and can wait on a dead peer for minutes).
GRACE_S = 5.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pump(stream, out, prefix):
    for line in iter(stream.readline, ""):
        out.write(prefix + line)
        out.flush()
    stream.close()


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv in (["-h"], ["--help"]):
        print("usage: python -m jaxemu.launch --processes N [--port P] [--grace S] -- "
              "montecarlo ARGS\n\n"
              "N local processes of `python -m jaxemu.montecarlo ARGS --campaign DIR` joined "
              "by jax.distributed on 127.0.0.1:P (default: a free port). When one fails, the "
              f"others get SIGTERM, then SIGKILL after S seconds (0..3600, default "
              f"{GRACE_S:g}).")
        return 0
    if "--" not in argv:
        print("usage: python -m jaxemu.launch --processes N [--port P] [--grace S] -- "
              "montecarlo ARGS", file=sys.stderr)
        return 2
    cut = argv.index("--")
    ap = argparse.ArgumentParser(prog="python -m jaxemu.launch",
                                 description="N local processes of a jaxemu command joined by "
                                             "jax.distributed.")
    ap.add_argument("--processes", type=int, required=True, help="number of processes")
    ap.add_argument("--port", type=int, help="coordinator port on 127.0.0.1 (default: free)")
    ap.add_argument("--grace", type=float, default=GRACE_S,
                    help="seconds (0..3600) the others get after SIGTERM before SIGKILL when "
                         f"one fails (default {GRACE_S:g})")
    a = ap.parse_args(argv[:cut])
    rest = argv[cut + 1:]
    if a.processes < 1:
        print(f"error: --processes must be >= 1, got {a.processes}", file=sys.stderr)
        return 2
    if a.port is not None and not 1 <= a.port <= 65535:
        print(f"error: --port must be a TCP port in 1..65535, got {a.port}", file=sys.stderr)
        return 2
    if not rest or rest[0] not in COMMANDS:
        print(f"error: the command after -- must be one of {sorted(COMMANDS)}", file=sys.stderr)
        return 2
    if "--campaign" not in rest:
        print("error: several processes share their work through --campaign DIR",
              file=sys.stderr)
        return 2
    if not 0 <= a.grace <= 3600:           # NaN fails too
        print(f"error: --grace must be 0..3600 seconds, got {a.grace}", file=sys.stderr)
        return 2
    port = a.port or _free_port()
    procs, pumps = [], []
    for i in range(a.processes):
        env = {**os.environ, "JAXEMU_COORDINATOR": f"127.0.0.1:{port}",
               "JAXEMU_NUM_PROCESSES": str(a.processes), "JAXEMU_PROCESS_ID": str(i)}
        cmd = [sys.executable, "-m", COMMANDS[rest[0]], *rest[1:]]
        if i == 0:
            procs.append(subprocess.Popen(cmd, env=env))
            continue
        p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             text=True)
        t = threading.Thread(target=_pump, args=(p.stdout, sys.stderr, f"[process {i}] "),
                             daemon=True)
        t.start()
        procs.append(p)
        pumps.append(t)

    codes = _supervise(procs, a.grace)
    for t in pumps:
        t.join(timeout=5)
    first = next((c for c in codes if c != 0), 0)
    return first if first >= 0 else 128 - first          # a signal N: 128 + N, as a shell


def _supervise(procs, grace: float = GRACE_S) -> list:
    """Wait for every process; when one fails (or on SIGTERM / Ctrl-C), SIGTERM the rest and
    SIGKILL whatever is still running `grace` seconds later. The processes' exit codes, the
    first failure first."""
    order, deadline = [], [None]

    def stop(signum=None, frame=None):
        if deadline[0] is None:
            deadline[0] = time.monotonic() + grace
            for p in procs:
                if p.poll() is None:
                    p.terminate()
    old = signal.signal(signal.SIGTERM, stop)
    try:
        while any(p.poll() is None for p in procs):
            for p in procs:
                if p.poll() not in (None, 0) and p not in order:
                    order.append(p)
            if order:
                stop()
            if deadline[0] is not None and time.monotonic() > deadline[0]:
                for p in procs:
                    if p.poll() is None:
                        p.kill()
            time.sleep(0.1)
    except KeyboardInterrupt:
        stop()
        for p in procs:                     # one deadline for all of them
            try:
                p.wait(timeout=max(0.0, deadline[0] - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
    finally:
        signal.signal(signal.SIGTERM, old)
    codes = [p.wait() for p in procs]
    return [p.returncode for p in order] + codes


if __name__ == "__main__":
    sys.exit(main())
