"""The static options of a rollout: their allowed values, their defaults (the one home of
both) and their eager checks.

`OPTIONS` holds every `jaxemu.simulate` keyword a gains file may record, with SPEC's default
(SPEC sections 5, 6 and 9). The checks raise ValueError/TypeError naming the option, before
anything is compiled.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["MODES", "INVERSIONS", "REFERENCES", "OPTIONS", "check_mode", "check_inversion",
           "check_reference", "check_dt", "check_positive_int", "check_bool", "check_options",
           "options_diff"]

#: Stick laws (SPEC section 5).
MODES = ("paper", "literal", "feedback")
#: Reference-stick inversions (SPEC section 5).
INVERSIONS = ("linear", "coupled")
#: What the reference sticks invert: "desired" (SPEC section 5, the paper's) or "spacecraft"
#: (beyond SPEC: the spacecraft's simulated state, see `jaxemu.inversion`).
REFERENCES = ("desired", "spacecraft")

#: `jaxemu.simulate` keywords a gains file's "options" may hold, with their defaults.
OPTIONS = {"dt": 0.01, "saturate": True, "inversion": "linear", "reference": "desired"}


def _one_of(name, value, allowed):
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
    return value


def check_mode(mode) -> str:
    return _one_of("mode", mode, MODES)


def check_inversion(inversion) -> str:
    return _one_of("inversion", inversion, INVERSIONS)


def check_reference(reference) -> str:
    return _one_of("reference", reference, REFERENCES)


def check_dt(dt) -> float:
    """A positive finite Python number of seconds (not a bool, not an array)."""
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating)) or not (
            math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive finite Python float (s), got {dt!r}")
    return float(dt)


def check_positive_int(name: str, v, allow_none: bool = False):
    """A positive Python/NumPy int (not a bool); None too when `allow_none`."""
    if v is None and allow_none:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise ValueError(f"{name} must be a positive int{' or None' if allow_none else ''}, "
                         f"got {v!r}")
    return int(v)


def check_bool(name: str, v) -> bool:
    if not isinstance(v, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False, got {v!r}")
    return bool(v)


def check_options(options: dict) -> dict:
    """Validate a dict of `OPTIONS` keywords (unknown names refused). Returns it."""
    unknown = sorted(set(options) - set(OPTIONS))
    if unknown:
        raise ValueError(f"unknown simulate option(s) {unknown}; allowed: {sorted(OPTIONS)}")
    full = {**OPTIONS, **options}
    check_dt(full["dt"])
    check_bool("saturate", full["saturate"])
    check_inversion(full["inversion"])
    check_reference(full["reference"])
    return options


def options_diff(options: dict) -> dict:
    """Only the options that differ from their defaults (what a gains file records)."""
    return {k: v for k, v in options.items() if OPTIONS.get(k) != v}
