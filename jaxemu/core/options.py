"""The static options of a rollout: their allowed values, their defaults (the one home of
both) and their eager checks.

`OPTIONS` holds every `jaxemu.simulate` keyword a gains file may record, with the model's default
(docs/model.md sections 5, 6 and 9). The checks raise ValueError/TypeError naming the option, before
anything is compiled.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from .components import component, static


__all__ = ["Options", "INVERSIONS", "REFERENCES", "TRACKS", "LATERAL_NOTE", "lateral_note",
           "OPTIONS", "STATIC_OPTIONS", "NUMERIC_OPTIONS", "LateralGains", "DEFAULT_LATERAL",
           "check_inversion", "check_reference", "check_track", "check_dt", "check_positive_int",
           "check_bool", "check_options", "options_diff", "check_track_weight", "as_lateral_gains",
           "split_options", "ADAPTS", "AdaptGains", "DEFAULT_ADAPT", "as_adapt_gains",
           "CATCH_UP_MAX", "check_catch_up", "TRIMS"]

#: Reference-stick inversions (docs/model.md section 5).
INVERSIONS = ("linear", "coupled")
#: What the reference sticks invert: "desired" (docs/model.md section 5, the paper's) or "spacecraft"
#: (beyond the model contract: the spacecraft's simulated state, see `jaxemu.emulation.inversion`).
REFERENCES = ("desired", "spacecraft")

#: What the helicopter emulates (docs/model.md section 11): "attitude" (h, phi; the paper's) or "position"
#: (h, y; its roll is whatever its thrust vector needs).
TRACKS = ("attitude", "position")

#: The footnote every command line prints under its lateral error columns when track is not
#: "position" (those columns are then not emulation errors anything tried to keep small).
LATERAL_NOTE = ("{col}: lateral distance helicopter - spacecraft, not emulated with track "
                "'attitude' (the default; `tune --track position` emulates it: docs/divert.md)")


def lateral_note(options: dict, col: str) -> str | None:
    """`LATERAL_NOTE` for the columns `col` when `options`' track (default `OPTIONS`') is not
    "position"; None when the lateral position is emulated."""
    return None if {**OPTIONS, **options}["track"] == "position" else LATERAL_NOTE.format(col=col)

#: `jaxemu.simulate` keywords a gains file's "options" may hold, with their defaults.
#: STATIC_OPTIONS are structure (static); NUMERIC_OPTIONS are numbers (leaves: changing them
#: never recompiles). lateral_gains / adapt_gains None mean their defaults
#: (`DEFAULT_LATERAL`, `jaxemu.emulation.adaptation.DEFAULT_ADAPT`); adapt_gains may be a partial dict.
OPTIONS = {"dt": 0.01, "saturate": True, "inversion": "linear", "reference": "desired",
           "track": "attitude", "track_weight": 1.0, "lateral_gains": None, "adapt": "none",
           "adapt_gains": None, "catch_up": 0, "trim": "model"}
STATIC_OPTIONS = ("dt", "saturate", "inversion", "reference", "track", "adapt", "catch_up",
                  "trim")
#: The longest collective catch-up (steps) `catch_up` may ask for.
CATCH_UP_MAX = 100
NUMERIC_OPTIONS = ("track_weight", "lateral_gains", "adapt_gains")


class LateralGains(NamedTuple):
    """PID of the lateral position error e_y = y_s - y_h [m] (track="position"), giving an
    acceleration correction [m/s^2] that becomes a roll correction of 1/g_h rad per m/s^2:
    k_y [1/s^2], kd_y [1/s], ki_y [1/s^3]."""
    k_y: Any
    kd_y: Any
    ki_y: Any


#: Hand-set lateral gains: an outer loop of ~1.4 rad/s and damping ~1, well inside the roll
#: loop's ~16 rad/s crossover (the default feedback roll gains).
DEFAULT_LATERAL = LateralGains(2.0, 3.0, 0.5)


#: Online adaptation of the emulator (`jaxemu.emulation.adaptation`).
ADAPTS = ("none", "disturbance", "parameters")
#: Where the emulator's collective trim comes from (beyond the model contract, docs/model.md
#: section 16.3): "model" (the model contract's: the inversion of the emulator's model) or
#: "measured" (the collective stick that held the helicopter's hover before the start, which
#: the testbed reads; `jaxemu.plants.helicopter.trim_stick`).
TRIMS = ("model", "measured")


class AdaptGains(NamedTuple):
    """Adaptation numbers (leaves: tunable). omega_h, omega_phi [rad/s]: observer bandwidths
    (disturbance); omega_f [rad/s]: regression filter; tau_forget [s]: forgetting time
    (lambda = exp(-dt/tau)); p0 [-]: prior variance of the relative estimates (0.01: a 10 %
    prior); sigma_e [m/s^2]: the equation error's std the prior is weighed against; r_min
    [-]: excitation threshold of the freezing rule (module docstring); d_max [m/s^2]: heave
    disturbance bound; dphi_max [rad/s^2]: roll disturbance bound; r_span [-]: relative bound
    of the parameter estimates (< 1). The tuner keeps them positive only through its guard
    (a step to a non-positive value gives a failed rollout and is rejected)."""
    omega_h: Any = 10.0
    omega_phi: Any = 10.0
    omega_f: Any = 4.0
    tau_forget: Any = 5.0
    p0: Any = 0.01
    sigma_e: Any = 0.3
    r_min: Any = 1e-4
    d_max: Any = 5.0
    dphi_max: Any = 50.0
    r_span: Any = 0.25


DEFAULT_ADAPT = AdaptGains()


def as_adapt_gains(g) -> AdaptGains:
    """AdaptGains from None (the defaults), an AdaptGains or a dict of some of its fields."""
    if g is None:
        return DEFAULT_ADAPT
    if isinstance(g, dict):
        unknown = sorted(set(g) - set(AdaptGains._fields))
        if unknown:
            raise ValueError(f"adapt_gains: unknown fields {unknown}; allowed "
                             f"{list(AdaptGains._fields)}")
        g = DEFAULT_ADAPT._replace(**g)
    if not isinstance(g, AdaptGains):
        raise TypeError(f"adapt_gains must be an AdaptGains or a dict, got {type(g).__name__}")
    for k, v in g._asdict().items():
        try:
            f = float(v)
        except (TypeError, ValueError):
            continue
        if isinstance(v, bool) or not math.isfinite(f) or f <= 0:
            raise ValueError(f"adapt_gains.{k} must be a finite number > 0, got {v!r}")
        if k == "r_span" and f >= 1:
            raise ValueError(f"adapt_gains.r_span must be < 1 (the estimates stay positive), "
                             f"got {v!r}")
    return g



def _one_of(name, value, allowed):
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
    return value


def check_inversion(inversion) -> str:
    return _one_of("inversion", inversion, INVERSIONS)


def check_reference(reference) -> str:
    return _one_of("reference", reference, REFERENCES)


def check_track(track) -> str:
    return _one_of("track", track, TRACKS)


def check_track_weight(w):
    """A number in [0, 1] (tracers pass)."""
    if isinstance(w, bool):
        raise ValueError(f"track_weight must be a number in [0, 1], got {w!r}")
    try:
        v = float(w)
    except (TypeError, ValueError):
        return w                                        # a tracer: checked in the scan
    if not (math.isfinite(v) and 0.0 <= v <= 1.0):
        raise ValueError(f"track_weight must be a number in [0, 1], got {w!r}")
    return w


def as_lateral_gains(g) -> LateralGains:
    """`LateralGains` from None (the default), a LateralGains or a dict of its 3 fields (a
    gains file's JSON); concrete values must be finite."""
    if g is None:
        return DEFAULT_LATERAL
    if isinstance(g, dict):
        if set(g) != set(LateralGains._fields):
            raise ValueError(f"lateral_gains needs exactly {list(LateralGains._fields)}, got "
                             f"{sorted(g)}")
        g = LateralGains(**g)
    if not isinstance(g, LateralGains):
        raise TypeError(f"lateral_gains must be a LateralGains or a dict, got "
                        f"{type(g).__name__}")
    for k, v in g._asdict().items():
        try:
            ok = math.isfinite(float(v))
        except (TypeError, ValueError):
            continue                                    # a tracer
        if isinstance(v, bool) or not ok:
            raise ValueError(f"lateral_gains.{k} must be finite, got {v!r}")
    return g


def split_options(options: dict):
    """(static options as a sorted tuple of items, numeric options as a dict), defaults
    filled in: the first is hashable (a jit static argument), the second a pytree."""
    full = {**OPTIONS, **options}
    static = tuple(sorted((k, full[k]) for k in STATIC_OPTIONS))
    numeric = {"track_weight": full["track_weight"],
               "lateral_gains": as_lateral_gains(full["lateral_gains"]),
               "adapt_gains": as_adapt_gains(full["adapt_gains"])}
    return static, numeric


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


def check_catch_up(v) -> int:
    """`catch_up`: a Python/NumPy int of steps in [0, CATCH_UP_MAX] (0: off; not a bool)."""
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= v <= CATCH_UP_MAX:
        raise ValueError(f"catch_up must be an int of steps in [0, {CATCH_UP_MAX}] (0: off), "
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
    check_track(full["track"])
    check_track_weight(full["track_weight"])
    as_lateral_gains(full["lateral_gains"])
    _one_of("adapt", full["adapt"], ADAPTS)
    as_adapt_gains(full["adapt_gains"])
    check_catch_up(full["catch_up"])
    _one_of("trim", full["trim"], TRIMS)
    if full["track"] == "position" and (full["reference"] != "spacecraft"
                                        or full["inversion"] != "coupled"):
        raise ValueError('track="position" inverts the spacecraft\'s simulated motion through '
                         'the helicopter\'s thrust vector: it needs reference="spacecraft" '
                         'and inversion="coupled"')
    return options


def options_diff(options: dict) -> dict:
    """Only the options that differ from their defaults (what a gains file records), in
    their JSON form (lateral_gains as a dict)."""
    out = {}
    for k, v in options.items():
        if k == "lateral_gains" and v is not None:
            v = {f: float(x) for f, x in as_lateral_gains(v)._asdict().items()}
        if k == "adapt_gains" and v is not None and not isinstance(v, dict):
            v = {f: float(x) for f, x in v._asdict().items()}
        if OPTIONS.get(k) != v:
            out[k] = v
    return out


@component
class Options:
    """The options of a rollout as one immutable value (docs/model.md sections 5, 6, 9, 11):
    structure static (part of the compiled program), numbers leaves (never recompile).

    dt [s], saturate, inversion, reference, track, adapt, catch_up [steps], trim: static;
    track_weight [-],
    lateral_gains (`LateralGains`), adapt_gains (`AdaptGains`): leaves. Build it with
    `Options.make(**keywords)` (the eager checks; None means a default) or from a gains file's
    JSON with `Options.from_json`; `to_json()` gives back what a gains file records (only
    what differs from the defaults).
    """
    track_weight: Any = 1.0
    lateral_gains: LateralGains = DEFAULT_LATERAL
    adapt_gains: AdaptGains = DEFAULT_ADAPT
    dt: float = static(0.01)
    saturate: bool = static(True)
    inversion: str = static("linear")
    reference: str = static("desired")
    track: str = static("attitude")
    adapt: str = static("none")
    catch_up: int = static(0)
    trim: str = static("model")

    @classmethod
    def make(cls, **kw) -> "Options":
        """Options from `jaxemu.simulate` keywords (unknown names refused, values checked)."""
        check_options(kw)
        full = {**OPTIONS, **kw}
        tw = full["track_weight"]
        return cls(track_weight=float(tw) if type(tw) is int else tw,   # 1 and 1.0: one program
                   lateral_gains=as_lateral_gains(full["lateral_gains"]),
                   adapt_gains=as_adapt_gains(full["adapt_gains"]), dt=check_dt(full["dt"]),
                   saturate=check_bool("saturate", full["saturate"]),
                   inversion=full["inversion"], reference=full["reference"],
                   track=full["track"], adapt=full["adapt"],
                   catch_up=check_catch_up(full["catch_up"]), trim=full["trim"])

    @classmethod
    def from_json(cls, d: dict) -> "Options":
        """Options from a gains file's "options" (a dict of keywords in their JSON form)."""
        return cls.make(**d)

    def keywords(self) -> dict:
        """Every option as a `jaxemu.simulate` keyword."""
        return {k: getattr(self, k) for k in OPTIONS}

    def to_json(self) -> dict:
        """The options that differ from their defaults, in their JSON form."""
        kw = self.keywords()
        for k, default in (("lateral_gains", DEFAULT_LATERAL), ("adapt_gains", DEFAULT_ADAPT)):
            if all(isinstance(v, (int, float)) for v in kw[k]) and tuple(kw[k]) == tuple(default):
                kw[k] = None
        return options_diff(kw)

    def replace(self, **kw) -> "Options":
        return Options.make(**{**self.keywords(), **kw})
