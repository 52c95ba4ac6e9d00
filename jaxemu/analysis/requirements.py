"""Margin requirements and the differentiable margin penalty the tuner adds to its loss
(docs/model.md section 13): bounds on the gain, phase and delay margins and on Ms, applied to
both loops of the `feedback` law, or to the composed adaptive loops (`composed`)."""
from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp

from ..core.params import Params
from ..emulation.emulator import Gains
from .composed import composed_grid_margins
from .stability import grid_margins, loops_of

__all__ = ["MarginRequirements", "margin_penalty", "scaled_loop"]


@dataclasses.dataclass(frozen=True)
class MarginRequirements:
    """Lower bounds on the gain margin [dB] (on |GM| in dB: a lower gain margin counts too),
    the phase margin [deg] and the delay margin [s], an upper bound on Ms [-]; None: no
    bound. They apply to both loops."""
    min_gain_margin_db: float | None = None
    min_phase_margin_deg: float | None = None
    max_ms: float | None = None
    min_delay_margin_s: float | None = None

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{f.name} must be a positive number, got {v!r}")
        if self.max_ms is not None and self.max_ms <= 1:
            raise ValueError(f"max_ms must be > 1 (Ms >= 1 always), got {self.max_ms}")

    @property
    def any(self) -> bool:
        return any(getattr(self, f.name) is not None for f in dataclasses.fields(self))

    def met(self, m: dict) -> bool:
        """All bounds met by a `loop_margins` dict (and the loop stable)."""
        if not m["stable"]:
            return False
        ok = True
        if self.min_gain_margin_db is not None:
            ok &= abs(m["gain_margin_db"]) >= self.min_gain_margin_db
        if self.min_phase_margin_deg is not None:
            ok &= m["phase_margin_deg"] >= self.min_phase_margin_deg
        if self.max_ms is not None:
            ok &= m["ms"] <= self.max_ms
        if self.min_delay_margin_s is not None:
            ok &= m["delay_margin_s"] >= self.min_delay_margin_s
        return bool(ok)


def _relu2(x, scale):
    return jnp.square(jnp.maximum(x, 0.0) / scale)


def margin_penalty(gains: Gains, params: Params, req: MarginRequirements, *,
                   dt: float = 0.01, omega=None, margin: float = 0.02,
                   height_scales=(1.0,), options: dict | None = None):
    """Differentiable penalty: zero when every bound of `req` holds with a relative `margin`
    to spare in both loops (and the closed loops are stable), else the sum of squared
    scaled violations (1 dB, 5 deg, 10 % of Ms, 5 ms). `height_scales` multiplies the height
    loop's gain: along a rollout the helicopter's heave gain is cos(phi) times its hover value
    (the only change of either loop's linearisation), so (1, cos(phi_max)) holds the bounds
    over a landing's roll range too. With options adapt != "none", the loops are the composed
    step's (`jaxemu.analysis.composed`: the PID with the adaptation; the heave-gain scale then acts on
    the PID's gains only, an approximation for the adaptation's own path)."""
    total = 0.0
    composed = options is not None and options.get("adapt", "none") != "none"
    for loop in loops_of(gains):
        for s in (height_scales if loop == "height" else (1.0,)):
            g = gains if s == 1.0 else scaled_loop(gains, loop, s)
            if composed:
                gm = composed_grid_margins(g, loop, params, options=options, dt=dt,
                                           omega=omega)
            else:
                gm = grid_margins(g, loop, params, dt=dt, omega=omega)
            total = total + _relu2(gm.spectral_radius - (1.0 - 1e-4), 1e-3)
            if req.min_gain_margin_db is not None:
                total = total + _relu2(req.min_gain_margin_db * (1 + margin)
                                       - jnp.abs(gm.gain_margin_db), 1.0)
            if req.min_phase_margin_deg is not None:
                total = total + _relu2(req.min_phase_margin_deg * (1 + margin)
                                       - gm.phase_margin_deg, 5.0)
            if req.max_ms is not None:
                total = total + _relu2(jnp.log(gm.ms) - jnp.log(req.max_ms * (1 - margin)),
                                       0.1)
            if req.min_delay_margin_s is not None:
                total = total + _relu2(req.min_delay_margin_s * (1 + margin)
                                       - gm.delay_margin_s, 0.005)
    return total


def scaled_loop(gains: Gains, loop: str, s):
    """The gains with the loop's PID scaled by s (the same L(z) as the plant's gain times s)."""
    if loop == "height":
        return gains._replace(k_coll=gains.k_coll * s, kd_coll=gains.kd_coll * s,
                              ki_coll=gains.ki_coll * s)
    return gains._replace(k_roll=gains.k_roll * s, kd_roll=gains.kd_roll * s,
                          ki_roll=gains.ki_roll * s)
