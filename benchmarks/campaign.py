"""Campaign throughput with 1 and 2 local processes, and a sketch of a large campaign.

    python -m benchmarks.campaign [--smoke] [--n 16384] [--chunk 2048] [--hosts 16]
                                  [--target 1e8]

Runs `python -m jaxemu.launch --processes P -- montecarlo --n N --chunk C --campaign DIR`
for P = 1, 2 (fresh directories), timing the whole command (start, compile and all) and
reading each process's own compute time from its log. The sketch scales the single-process
rate (per host = per 2-core machine like this one) to `--target` landings on `--hosts`
hosts: hours, chunk count and the disk space of the chunk files (measured bytes/scenario).
"""
from __future__ import annotations

import argparse
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time

from .common import write_results

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def run(processes: int, n: int, chunk: int) -> dict:
    d = tempfile.mkdtemp(prefix="jaxemu-campaign-")
    try:
        cmd = [sys.executable, "-m", "jaxemu.launch", "--processes", str(processes), "--",
               "montecarlo", "--n", str(n), "--chunk", str(chunk), "--seed", "0",
               "--campaign", os.path.join(d, "c")]
        t0 = time.perf_counter()
        r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True,
                           env={**os.environ, "PYTHONPATH": ROOT})
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise RuntimeError(r.stderr[-3000:])
        chunk_s = [float(x) for x in re.findall(r"computed scenarios \S+ \(([\d.]+) s\)",
                                                r.stderr)]
        files = [f for f in os.listdir(os.path.join(d, "c")) if f.startswith("chunk-")]
        size = sum(os.path.getsize(os.path.join(d, "c", f)) for f in files)
        return {"processes": processes, "n": n, "chunk": chunk, "wall_s": wall,
                "scenarios_per_s_wall": n / wall, "chunk_seconds": chunk_s,
                "compute_s_per_process": sum(chunk_s) / processes,
                "bytes_per_scenario": size / n}
    finally:
        shutil.rmtree(d, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.campaign",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--n", type=int, default=16384)
    ap.add_argument("--chunk", type=int, default=2048)
    ap.add_argument("--hosts", type=int, default=16)
    ap.add_argument("--target", type=float, default=1e8)
    ap.add_argument("--target-chunk", type=int, default=100000,
                    help="chunk size of the sketched campaign")
    a = ap.parse_args(argv)
    if a.smoke:
        a.n, a.chunk = 64, 32
    rows = [run(p, a.n, a.chunk) for p in (1, 2)]
    one = rows[0]
    # steady rate of one process from its chunk times, excluding the first (compile) chunk
    steady = one["chunk_seconds"][1:] or one["chunk_seconds"]
    rate = a.chunk * len(steady) / sum(steady)
    hours = a.target / (rate * a.hosts) / 3600
    chunks = int(-(-a.target // a.target_chunk))
    sketch = {"landings": a.target, "hosts": a.hosts, "per_host_scenarios_per_s": rate,
              "hours": hours, "chunk": a.target_chunk, "chunks": chunks,
              "disk_gb": a.target * one["bytes_per_scenario"] / 1e9}
    print(f"CPU: {cpu_model()}, {os.cpu_count()} cores; default scenarios (tf 8-20 s, 2000 "
          f"steps), float32")
    print(f"{'processes':>9} {'wall s':>8} {'scenarios/s (wall)':>19} {'compute s/process':>18} "
          f"{'bytes/scenario':>15}")
    for r in rows:
        print(f"{r['processes']:>9} {r['wall_s']:>8.1f} {r['scenarios_per_s_wall']:>19.0f} "
              f"{r['compute_s_per_process']:>18.2f} {r['bytes_per_scenario']:>15.1f}")
    print(f"sketch: {a.target:.0e} landings on {a.hosts} hosts like this one at "
          f"{rate:.0f} scenarios/s each: {hours:.1f} h, {chunks} chunks of {a.target_chunk}, "
          f"{sketch['disk_gb']:.1f} GB of chunk files")
    print("wrote", write_results("campaign", {"cpu": cpu_model(), "rows": rows,
                                              "sketch": sketch}, a.smoke))
    return 0


if __name__ == "__main__":
    sys.exit(main())
