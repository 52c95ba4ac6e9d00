"""Reading a gains file (written by `python -m tuning.tune`): the gains, their stick law and
the simulate options that reproduce the tuned system. Used by the Monte-Carlo CLI; the tuner
writes and checkpoints these files (tuning.gainsfile)."""
from __future__ import annotations

import json
import math

from .emulator import MODES, Gains
from .simulate import check_simulate_options

__all__ = ["SIM_OPTIONS", "GainsFileError", "check_options", "load_gains_file"]

#: simulate keywords a gains file may record in "options", with their defaults.
SIM_OPTIONS = {"dt": 0.01, "saturate": True, "inversion": "linear", "reference": "desired"}


class GainsFileError(ValueError):
    """An unreadable, incomplete or invalid gains file."""


def check_options(options: dict) -> dict:
    """Validate simulate options eagerly, with simulate's own messages."""
    unknown = sorted(set(options) - set(SIM_OPTIONS))
    if unknown:
        raise ValueError(f"unknown simulate option(s) {unknown}; allowed: {sorted(SIM_OPTIONS)}")
    full = {**SIM_OPTIONS, **options}
    check_simulate_options(full["dt"], None, "paper", full["saturate"], full["inversion"], None,
                           None, full["reference"])
    return options


def load_gains_file(path: str) -> dict:
    """Read and validate a gains file; the payload with "gains" as `Gains` and "options".

    Raises GainsFileError (a ValueError) naming what is missing or wrong.
    """
    try:
        with open(path) as f:
            payload = json.load(f)
    except OSError as e:
        raise GainsFileError(f"cannot read gains file {path!r}: {e.strerror}") from None
    except json.JSONDecodeError as e:
        raise GainsFileError(f"gains file {path!r} is not valid JSON: {e.msg} "
                             f"(line {e.lineno})") from None
    if not isinstance(payload, dict):
        raise GainsFileError(f"gains file {path!r} must hold a JSON object")
    for key in ("gains", "mode"):
        if key not in payload:
            raise GainsFileError(f"gains file {path!r} has no {key!r} entry")
    g = payload["gains"]
    missing = [k for k in Gains._fields if not isinstance(g, dict) or k not in g]
    if missing:
        raise GainsFileError(f"gains file {path!r}: gains lack {missing}")
    vals = []
    for k in Gains._fields:
        v = g[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise GainsFileError(f"gains file {path!r}: gain {k} must be a finite number, "
                                 f"got {v!r}")
        vals.append(float(v))
    if payload["mode"] not in MODES:
        raise GainsFileError(f"gains file {path!r}: mode must be one of {MODES}, "
                             f"got {payload['mode']!r}")
    options = payload.get("options", {})
    if not isinstance(options, dict):
        raise GainsFileError(f"gains file {path!r}: options must be an object")
    try:
        check_options(options)
    except (ValueError, TypeError) as e:
        raise GainsFileError(f"gains file {path!r}: {e}") from None
    return {**payload, "gains": Gains(*vals), "options": options}
