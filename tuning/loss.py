"""The tuning loss, on the rollout engine's metrics-only path (`observer=SaveMetrics()`); a
gradient over a large enough batch and horizon rematerialises the scan in `checkpoint`
segments, so its memory does not grow with the horizon but for one carry a segment
(`checkpoint_segment`).

Per trajectory (`jaxemu.engine.metrics`' means over its valid samples and input steps):
    mse_ez / z_scale^2 + mse_ephi / phi_scale^2 + effort * mse_stick_rate
      + saturation * mse_excess
with track="position" the roll term is the lateral one, mse_ey / y_scale^2 (the roll mismatch
is whatever the thrust vector needs, reported, not penalised); in 3-D the attitude term is
(mse_ephi + mse_etheta + mse_epsi) / phi_scale^2 (`_error_terms`).
Over the batch: the mean, a soft maximum (power mean of exponent `worst_p` > 1), or the CVaR.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

import jaxemu as je
from jaxemu.core.options import OPTIONS

__all__ = ["LossConfig", "LossAux", "trajectory_losses", "reduce_batch", "batch_loss", "merged_numeric",
           "checkpoint_segment"]


@dataclasses.dataclass(frozen=True)
class LossConfig:
    """z_scale [m], phi_scale [rad], y_scale [m] (track="position"): error normalisation. effort [s^2]: weight of the time
    average of squared stick rates (rad/s)^2. saturation [1/rad^2]: weight of the time average
    of the squared stick excess beyond its limit (a differentiable measure of saturation time).
    worst_p: batch reduction, 1 = mean, > 1 = power mean (soft maximum). cvar_alpha: if > 0,
    the batch loss is the CVaR at level alpha instead: the mean of the worst (1 - alpha)
    fraction of the trajectories (at least one). peak [-]: weight of (max|e_z| / z_scale)^2,
    each trajectory's worst height error (a minimax term in time: its gradient is the worst
    sample's; the mean-square terms weigh a short early peak little). psi_scale [rad]: the 3-D
    yaw error's scale (None: phi_scale, as before it existed)."""
    z_scale: float = 1.0
    phi_scale: float = 0.01
    y_scale: float = 1.0
    effort: float = 0.0
    saturation: float = 0.0
    worst_p: float = 1.0
    cvar_alpha: float = 0.0
    peak: float = 0.0
    psi_scale: float | None = None

    def __post_init__(self):
        for f in ("z_scale", "phi_scale", "y_scale"):
            if not getattr(self, f) > 0:
                raise ValueError(f"{f} must be > 0, got {getattr(self, f)}")
        if self.psi_scale is not None and not self.psi_scale > 0:
            raise ValueError(f"psi_scale must be > 0, got {self.psi_scale}")
        for f in ("effort", "saturation", "peak"):
            if not getattr(self, f) >= 0:
                raise ValueError(f"{f} must be >= 0, got {getattr(self, f)}")
        if not self.worst_p >= 1:
            raise ValueError(f"worst_p must be >= 1, got {self.worst_p}")
        if not 0 <= self.cvar_alpha < 1:
            raise ValueError(f"alpha must be in [0, 1), got {self.cvar_alpha}")


class LossAux(NamedTuple):
    per_trajectory: Any   # (B,) loss of each trajectory
    diverged: Any         # (B,) status != ok
    max_ez: Any           # (B,)
    max_ephi: Any
    status: Any           # (B,) jaxemu.Status codes


def _error_terms(e, cfg: LossConfig, track: str):
    """The emulation-error part. Planar: mse_ez / z_scale^2 + mse_ephi / phi_scale^2 (with
    track="position" mse_ey / y_scale^2 instead of the roll). 3-D (`TrackingErrors3D`):
    mse_ez / z_scale^2 + (mse_ephi + mse_etheta + mse_epsi) / phi_scale^2 (mse_epsi over
    psi_scale^2 when it is set), with
    track="position" (mse_ex + mse_ey) / y_scale^2 + mse_epsi / phi_scale^2 instead of the
    attitude (roll and pitch are whatever the thrust vector needs)."""
    if isinstance(e, je.TrackingErrors3D):
        m = e.mse
        psi = cfg.phi_scale if cfg.psi_scale is None else cfg.psi_scale
        if track == "position":
            second = (m["ex"] + m["ey"]) / cfg.y_scale**2 + m["epsi"] / psi**2
        elif cfg.psi_scale is None:        # one sum over the three angles, as before psi_scale
            second = (m["ephi"] + m["etheta"] + m["epsi"]) / cfg.phi_scale**2
        else:
            second = (m["ephi"] + m["etheta"]) / cfg.phi_scale**2 + m["epsi"] / psi**2
        return m["ez"] / cfg.z_scale**2 + second
    second = (e.mse_ey / cfg.y_scale**2 if track == "position"
              else e.mse_ephi / cfg.phi_scale**2)
    return e.mse_ez / cfg.z_scale**2 + second


def trajectory_losses(e: je.TrackingErrors, cfg: LossConfig, track: str = "attitude"):
    """(B,) loss of each trajectory from its `TrackingErrors` (or `TrackingErrors3D`)."""
    loss = _error_terms(e, cfg, track)
    if cfg.effort:
        loss = loss + cfg.effort * e.mse_stick_rate
    if cfg.saturation:
        loss = loss + cfg.saturation * e.mse_excess
    if cfg.peak:
        loss = loss + cfg.peak * (e.max_ez / cfg.z_scale) ** 2
    return loss


def reduce_batch(per, cfg: LossConfig):
    if cfg.cvar_alpha > 0:
        k = max(1, int(round((1.0 - cfg.cvar_alpha) * per.shape[0])))
        return jnp.mean(jax.lax.top_k(per, k)[0])
    if cfg.worst_p == 1:
        return jnp.mean(per)
    top = jnp.max(per)      # factored out: per**p overflows float32 for large p
    return top * jnp.mean((per / top) ** cfg.worst_p) ** (1.0 / cfg.worst_p)


#: Trajectory-steps (batch x horizon) up to which a gradient keeps every step's residuals
#: instead of rematerialising (`checkpoint_segment`). Measured (`python -m benchmarks.memory
#: --tuning-loss`, docs/performance.md "Rematerialisation only when it pays"): the residuals
#: of the tuning loss's gradient take 105 B a trajectory-step (planar feedback, reference
#: spacecraft) and 414 B (3-D feedback), float32, so at this bound ~0.2 and ~0.8 GiB (twice
#: that in float64; other modes and options were not measured); below it the rematerialised
#: program took 1.6-1.7x the tracing and 2.6-2.9x the compile time for nothing (a tuner's
#: batch of 64 landings of 20 s is 128k trajectory-steps).
REMAT_ABOVE = 2 ** 21


def checkpoint_segment(n_steps: int, batch: int = 1) -> int | None:
    """Rematerialisation segment of a gradient over `batch` trajectories of n steps:
    ceil(sqrt(n)) (memory ~ 2 sqrt(n) step carries instead of n steps of residuals) when
    batch x n exceeds `REMAT_ABOVE` and n > 256; None (no rematerialisation) otherwise.
    Changed 2026-12-22: before, every n > 256 was segmented whatever the batch (the old
    `checkpoint_segment(n)` is now `checkpoint_segment(n, 1)`, None up to 2^21 steps)."""
    if n_steps <= 256 or n_steps * max(1, int(batch)) <= REMAT_ABOVE:
        return None
    return int(math.ceil(math.sqrt(n_steps)))


def merged_numeric(options: dict, numeric: dict) -> dict:
    """The tuned numeric options over the configured ones: a tuned adapt_gains dict holds the
    tuned fields only, the configured one (if any) the rest."""
    out = dict(numeric)
    if "adapt_gains" in out and isinstance(options.get("adapt_gains"), dict):
        out["adapt_gains"] = {**options["adapt_gains"], **out["adapt_gains"]}
    return out


def batch_loss(gains: je.Gains, batch: je.Trajectory, params: je.Params, cfg: LossConfig, *,
               mode: str, n_steps: int, options: dict, model: je.Params | None = None,
               params_batched: bool = False, controller=None, checkpoint="auto",
               numeric: dict | None = None):
    """Scalar loss of `gains` over `batch` and its `LossAux`, differentiable in gains and params.
    The batch runs under `vmap`; with `params_batched=True`, `params` carries one set per
    trajectory along the same leading axis (robust tuning over model uncertainty), while
    `model` (default: nominal `params`) stays unbatched. `controller` replaces Eq. 6 (any
    controller of `jaxemu.control.controller`); `checkpoint` is the rematerialisation segment
    ("auto": `checkpoint_segment(n_steps, batch size)`). `numeric`: numeric simulate options given as
    traced values (track_weight, lateral_gains), e.g. while they are tuned."""
    opts = {**OPTIONS, **options, **merged_numeric(options, numeric or {})}
    if params_batched and model is None:
        raise ValueError("params_batched=True needs an unbatched nominal model")
    count = math.prod(batch.shape)
    seg = checkpoint_segment(n_steps, count) if checkpoint == "auto" else checkpoint
    sim = lambda tr, p: je.simulate(tr, gains, p, mode=mode, n_steps=n_steps, model=model,
                                    controller=controller, checkpoint=seg,
                                    observer=je.SaveMetrics(), **opts)
    e = jax.vmap(sim, in_axes=(0, 0 if params_batched else None))(batch, params)
    per = trajectory_losses(e, cfg, opts["track"])
    return reduce_batch(per, cfg), LossAux(per, e.diverged, e.max_ez, e.max_ephi, e.status)
