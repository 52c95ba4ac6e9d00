"""The params file (docs/model.md section 12): a helicopter model with its uncertainty, written by the
identification and read by every command that takes `--params FILE`.

    {"params": {every Params field: value}, "std": {free name: 1-sigma, absolute},
     "free": [...], "correlation": [[...]], "fit": {"rms_z", "rms_phi", "rms_y",
     "n_samples"}, "logs": [...]}

Only "params" is required, and within it any constant may be missing: it then takes the
`Params` default (so files written before section 14's constants existed still read).
Files are written atomically; non-finite values are refused, except +-inf for the thrust
limits f_min, f_max and the yaw-torque limit n_max (written as the strings "inf", "-inf").
"""
from __future__ import annotations

import math

import numpy as np

from ..core.jsonio import read_json, json_number, write_json_atomic
from ..core.params import FIELDS, MAY_BE_INFINITE, Params, validate_params

__all__ = ["ParamsFileError", "load_params_file", "write_params_file", "params_to_json",
           "params_from_json", "payload_to_json"]


class ParamsFileError(ValueError):
    """An unreadable, incomplete or invalid params file."""


def params_to_json(p: Params) -> dict:
    return {f: json_number(getattr(p, f)) for f in FIELDS}


def params_from_json(d: dict) -> Params:
    """Inverse of `params_to_json` (validated)."""
    return validate_params(Params(**{k: float(v) for k, v in d.items()}))


def payload_to_json(pf: dict) -> dict:
    """A loaded params file back in its JSON form (params as numbers, "inf" strings)."""
    out = {k: v for k, v in pf.items() if k != "params"}
    out["params"] = params_to_json(pf["params"])
    if "correlation" in out and out["correlation"] is not None:
        out["correlation"] = np.asarray(out["correlation"], float).tolist()
    return out


def write_params_file(path: str, params: Params, **extra) -> dict:
    """Write `params` (and `extra` keys: std, free, correlation, fit, logs) atomically."""
    payload = {"params": params_to_json(params), **extra}
    write_json_atomic(path, payload)
    return payload


def load_params_file(path: str) -> dict:
    """Read and validate; returns the payload with "params" as a `Params` (and "std",
    "free", "correlation" checked for shape and finiteness when present)."""
    payload = read_json(path, "params file", ParamsFileError)
    if not isinstance(payload, dict) or not isinstance(payload.get("params"), dict):
        raise ParamsFileError(f"params file {path!r} needs a 'params' object")
    raw = payload["params"]
    unknown = sorted(set(raw) - set(FIELDS))
    if unknown:
        raise ParamsFileError(f"params file {path!r}: unknown constants {unknown}")
    vals = {}
    for k, v in raw.items():
        if isinstance(v, str) and v in ("inf", "-inf") and k in MAY_BE_INFINITE:
            v = float(v)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ParamsFileError(f"params file {path!r}: {k} must be a number, got {v!r}")
        vals[k] = float(v)
    try:
        params = validate_params(Params(**vals), "params")
    except (ValueError, TypeError) as e:
        raise ParamsFileError(f"params file {path!r}: {e}") from None
    free = payload.get("free", [])
    std = payload.get("std", {})
    if not (isinstance(free, list) and all(f in FIELDS for f in free)):
        raise ParamsFileError(f"params file {path!r}: 'free' must list Params fields")
    if not (isinstance(std, dict) and all(k in FIELDS for k in std)):
        raise ParamsFileError(f"params file {path!r}: 'std' must map Params fields to sigmas")
    for k, v in std.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v)
                                                                         and v >= 0):
            raise ParamsFileError(f"params file {path!r}: std of {k} must be >= 0, got {v!r}")
    corr = payload.get("correlation")
    if corr is not None:
        c = np.asarray(corr, float)
        if c.shape != (len(free), len(free)) or not np.all(np.isfinite(c)):
            raise ParamsFileError(f"params file {path!r}: correlation must be a finite "
                                  f"{len(free)} x {len(free)} matrix (one row per free name)")
    return {**payload, "params": params, "free": free, "std": std}
