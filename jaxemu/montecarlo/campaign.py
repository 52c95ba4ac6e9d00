"""Monte-Carlo campaigns in a directory: the global scenario stream split into numbered
chunks, one file each, written atomically with a checksum; several processes (hosts) share
the chunks by index; a rerun computes only what is missing or damaged.

    DIR/campaign.json        the arguments that determine the results (a rerun with other
                             arguments is refused) and the chunk layout
    DIR/chunk-000000.npz     scenarios [0, chunk): their inputs, their metrics, a SHA-256 of
    DIR/chunk-000001.npz     both; written to a temporary file, then renamed
    ...

Chunk k holds scenarios k*chunk .. (k+1)*chunk - 1 of the stream (scenario i depends on
fold_in(key, i) alone), so the per-scenario metrics, and the summary built from all chunk
files in scenario order, are bit-identical whatever the number of processes, devices and
the chunk size, and equal to one `monte_carlo` call over all scenarios. Process p of P
computes the chunks k with k % P == p; process 0 waits for every chunk file and writes the
summary.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import time
import warnings

import numpy as np

from ..core.jsonio import write_atomic, write_json_atomic
from .runner import MonteCarloResult, monte_carlo, summarise_metrics

__all__ = ["CampaignError", "CampaignWarning", "run_campaign", "chunk_path", "read_chunk",
           "write_chunk", "collect"]

MANIFEST = "campaign.json"
VERSION = 1


class CampaignError(ValueError):
    """A campaign directory that cannot be used for these arguments."""


class CampaignWarning(UserWarning):
    """A damaged chunk file found and recomputed."""


def chunk_path(d: str, k: int) -> str:
    return os.path.join(d, f"chunk-{k:06d}.npz")


def _digest(arrays: dict) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def write_chunk(path: str, first: int, metrics: dict, inputs: dict) -> None:
    """One chunk file, atomically (temporary file + fsync + rename), with its checksum."""
    arrays = {"index": np.arange(first, first + len(metrics["max_ez"]), dtype=np.int64),
              **{f"metric.{k}": np.asarray(v) for k, v in metrics.items()},
              **{f"input.{k}": np.asarray(v) for k, v in inputs.items()}}
    write_atomic(path, lambda f: np.savez(f, sha256=np.array(_digest(arrays)), **arrays),
                 binary=True, suffix=".npz")


def read_chunk(path: str, first: int, count: int):
    """(metrics, inputs) of a chunk file, or None when it is missing, truncated, corrupted
    (checksum) or not the chunk expected (first scenario, count)."""
    if not os.path.exists(path):
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files if k != "sha256"}
            digest = str(z["sha256"])
    except Exception:
        return None
    if digest != _digest(arrays):
        return None
    idx = arrays.get("index")
    if idx is None or len(idx) != count or (count and int(idx[0]) != first):
        return None
    metrics = {k[7:]: v for k, v in arrays.items() if k.startswith("metric.")}
    inputs = {k[6:]: v for k, v in arrays.items() if k.startswith("input.")}
    return metrics, inputs


def _manifest(d: str, config: dict, n: int, chunk: int) -> dict:
    want = {"version": VERSION, "config": config, "n": n, "chunk": chunk,
            "chunks": -(-n // chunk)}
    path = os.path.join(d, MANIFEST)
    if os.path.exists(path):
        try:
            with open(path) as f:
                have = json.load(f)
        except (OSError, json.JSONDecodeError) as e:
            raise CampaignError(f"{path} is unreadable ({e}); remove the directory or use "
                                f"another") from None
        if have != want:
            diff = sorted(k for k in set(want["config"]) | set(have.get("config", {}))
                          if want["config"].get(k) != have.get("config", {}).get(k))
            diff += [k for k in ("n", "chunk") if have.get(k) != want[k]]
            raise CampaignError(f"{d} was made with other arguments (differ: "
                                f"{', '.join(diff) or 'format'}); use another --campaign "
                                f"directory or the same arguments")
        return have
    write_json_atomic(path, want)        # identical content from every process: a safe race
    return want


def _bounds(k: int, n: int, chunk: int):
    first = k * chunk
    return first, min(chunk, n - first)


def run_campaign(d: str, config: dict, key, n: int, gains, *, chunk: int,
                 process_index: int = 0, process_count: int = 1, log=None,
                 wait_timeout: float = 86400.0, poll: float = 0.5, **mc_kwargs):
    """Compute this process's missing chunks of the campaign in `d`, then (process 0) wait
    for all chunks and return the `MonteCarloResult` of the whole stream; other processes
    return None. `config` is what determines the results (compared with the directory's
    manifest); `mc_kwargs` go to `monte_carlo` (mode, params, dist, options, controller)."""
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    os.makedirs(d, exist_ok=True)
    man = _manifest(d, config, n, chunk)
    batch = min(chunk, 8192)
    t0 = time.perf_counter()
    done = 0
    for k in range(man["chunks"]):
        if k % process_count != process_index:
            continue
        first, count = _bounds(k, n, chunk)
        path = chunk_path(d, k)
        if read_chunk(path, first, count) is not None:
            log(f"chunk {k}: present, skipped")
            continue
        if os.path.exists(path):
            warnings.warn(f"chunk file {path} is damaged (truncated, corrupted or not chunk "
                          f"{k}): recomputing it", CampaignWarning, stacklevel=2)
            log(f"chunk {k}: damaged, recomputing")
        tk = time.perf_counter()
        res = monte_carlo(key, count, gains, first=first, chunk=batch, warmup=False,
                          **mc_kwargs)
        write_chunk(path, first, res.metrics, res.inputs)
        done += count
        log(f"chunk {k}: computed scenarios {first}..{first + count - 1} "
            f"({time.perf_counter() - tk:.2f} s)")
    seconds = time.perf_counter() - t0
    if process_index != 0:
        return None
    return collect(d, man, n, chunk, log=log, timeout=wait_timeout, poll=poll,
                   info={"seconds_this_process": seconds, "scenarios_this_process": done,
                         "processes": process_count})


def collect(d: str, man: dict, n: int, chunk: int, *, log, timeout: float, poll: float,
            info: dict) -> MonteCarloResult:
    """Wait for every chunk file to be present and valid; the result of the whole stream."""
    parts = {}
    deadline = time.monotonic() + timeout
    waiting_said = False
    while True:
        for k in range(man["chunks"]):
            if k not in parts:
                got = read_chunk(chunk_path(d, k), *_bounds(k, n, chunk))
                if got is not None:
                    parts[k] = got
        if len(parts) == man["chunks"]:
            break
        if time.monotonic() > deadline:
            raise CampaignError(f"{man['chunks'] - len(parts)} chunk(s) of {d} still missing "
                                f"after {timeout:.0f} s")
        if not waiting_said:
            log(f"waiting for {man['chunks'] - len(parts)} chunk(s) of other processes")
            waiting_said = True
        time.sleep(poll)
    order = range(man["chunks"])
    metrics = {k: np.concatenate([parts[i][0][k] for i in order]) for k in parts[0][0]}
    inputs = {k: np.concatenate([parts[i][1][k] for i in order]) for k in parts[0][1]}
    return MonteCarloResult(metrics, inputs, summarise_metrics(metrics),
                            {"n": n, "chunk": chunk, "chunks": man["chunks"], **info})
