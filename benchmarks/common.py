"""Shared helpers of the benchmarks: timing, machine description, JSON output."""
from __future__ import annotations

import json
import os
import platform
import time

import jax

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "jax": jax.__version__, "backend": jax.default_backend(),
            "devices": [str(d) for d in jax.devices()], "x64": bool(jax.config.jax_enable_x64),
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
            # True in the test suite's smoke runs (tests/conftest.py), False by default
            "disable_most_optimizations": bool(
                jax.config.read("jax_disable_most_optimizations"))}


def timed(fn, *args, repeat: int = 3):
    """(first-call seconds including compile, best of `repeat` seconds, result)."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return first, best, out


def write_results(name: str, payload: dict, smoke: bool) -> str:
    os.makedirs(RESULTS, exist_ok=True)
    path = os.path.join(RESULTS, f"{name}{'_smoke' if smoke else ''}.json")
    with open(path, "w") as f:
        json.dump({"machine": machine(), **payload}, f, indent=1)
    return path
