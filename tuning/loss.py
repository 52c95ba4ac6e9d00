"""The tuning loss on `jaxemu.simulate` under `jit(vmap(...))`.

Per trajectory: time average over its valid samples of (e_z / z_scale)^2 + (e_phi / phi_scale)^2,
plus optional stick-effort and saturation terms. Over the batch: the mean, or a soft maximum
(power mean of exponent `worst_p` > 1, which tends to the max as p grows) so that the worst
trajectory is not averaged away.
"""
from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

import jaxemu as je
from jaxemu.gainsfile import SIM_OPTIONS, check_options

__all__ = ["LossConfig", "LossAux", "trajectory_losses", "reduce_batch", "batch_loss",
           "SIM_OPTIONS", "check_options"]

@dataclasses.dataclass(frozen=True)
class LossConfig:
    """z_scale [m], phi_scale [rad]: error normalisation. effort [s^2]: weight of the time
    average of squared stick rates (rad/s)^2. saturation [1/rad^2]: weight of the time average
    of the squared stick excess beyond its limit (a differentiable measure of saturation time).
    worst_p: batch reduction, 1 = mean, > 1 = power mean (soft maximum). cvar_alpha: if > 0,
    the batch loss is the CVaR at level alpha instead: the mean of the worst (1 - alpha)
    fraction of the trajectories (at least one)."""
    z_scale: float = 1.0
    phi_scale: float = 0.01
    effort: float = 0.0
    saturation: float = 0.0
    worst_p: float = 1.0
    cvar_alpha: float = 0.0

    def __post_init__(self):
        for f in ("z_scale", "phi_scale"):
            if not getattr(self, f) > 0:
                raise ValueError(f"{f} must be > 0, got {getattr(self, f)}")
        for f in ("effort", "saturation"):
            if not getattr(self, f) >= 0:
                raise ValueError(f"{f} must be >= 0, got {getattr(self, f)}")
        if not self.worst_p >= 1:
            raise ValueError(f"worst_p must be >= 1, got {self.worst_p}")
        if not 0 <= self.cvar_alpha < 1:
            raise ValueError(f"alpha must be in [0, 1), got {self.cvar_alpha}")


class LossAux(NamedTuple):
    per_trajectory: Any   # (B,) loss of each trajectory
    diverged: Any         # (B,) rollout.diverged
    max_ez: Any           # (B,)
    max_ephi: Any


def trajectory_losses(r: je.Rollout, cfg: LossConfig, dt: float):
    """(B,) loss of each trajectory of a batched rollout."""
    m = r.valid
    cnt = jnp.sum(m, axis=-1)
    ez = jnp.where(m, r.z_h - r.z_s, 0.0) / cfg.z_scale
    ephi = jnp.where(m, r.phi_h - r.phi_s, 0.0) / cfg.phi_scale
    loss = jnp.sum(ez**2 + ephi**2, axis=-1) / cnt
    mu = m[..., :-1]
    cnt_u = jnp.sum(mu, axis=-1)
    if cfg.effort:
        rate = lambda s: jnp.diff(s, axis=-1, prepend=s[..., :1]) / dt
        eff = jnp.where(mu, rate(r.delta_coll) ** 2 + rate(r.delta_roll) ** 2, 0.0)
        loss = loss + cfg.effort * jnp.sum(eff, axis=-1) / cnt_u
    if cfg.saturation:
        loss = loss + cfg.saturation * jnp.sum(jnp.where(mu, r.stick_excess**2, 0.0), -1) / cnt_u
    return loss


def reduce_batch(per, cfg: LossConfig):
    if cfg.cvar_alpha > 0:
        k = max(1, int(round((1.0 - cfg.cvar_alpha) * per.shape[0])))
        return jnp.mean(jax.lax.top_k(per, k)[0])
    if cfg.worst_p == 1:
        return jnp.mean(per)
    top = jnp.max(per)      # factored out: per**p overflows float32 for large p
    return top * jnp.mean((per / top) ** cfg.worst_p) ** (1.0 / cfg.worst_p)


def batch_loss(gains: je.Gains, batch: je.Trajectory, params: je.Params, cfg: LossConfig, *,
               mode: str, n_steps: int, options: dict, model: je.Params | None = None,
               params_batched: bool = False):
    """Scalar loss of `gains` over `batch` and its `LossAux`, differentiable in gains and params.
    The batch runs under `vmap`; with `params_batched=True`, `params` carries one set per
    trajectory along the same leading axis (robust tuning over model uncertainty), while
    `model` (default: nominal `params`) stays unbatched."""
    opts = {**SIM_OPTIONS, **options}
    if params_batched and model is None:
        raise ValueError("params_batched=True needs an unbatched nominal model")
    sim = lambda tr, p: je.simulate(tr, gains, p, mode=mode, n_steps=n_steps, model=model,
                                    **opts)
    r = jax.vmap(sim, in_axes=(0, 0 if params_batched else None))(batch, params)
    per = trajectory_losses(r, cfg, opts["dt"])
    e = je.tracking_errors(r)
    return reduce_batch(per, cfg), LossAux(per, r.diverged, e.max_ez, e.max_ephi)
