"""The tuner's side of the learned feed-forward (docs/learned.md, `--learned mlp`): the fresh
network of a configuration and its place in the gains file."""
from __future__ import annotations

import math

import jaxemu as je

__all__ = ["LEARNED_KINDS", "check_learned_config", "start_network", "split_learned"]

#: The networks `--learned` offers.
LEARNED_KINDS = ("mlp",)


def check_learned_config(cfg) -> None:
    """ValueError naming the learned option of a `TuneConfig` that cannot work."""
    if cfg.learned is None:
        if cfg.freeze_gains:
            raise ValueError("--freeze-gains trains the learned feed-forward alone: it needs "
                             "--learned mlp")
        return
    if cfg.learned not in LEARNED_KINDS:
        raise ValueError(f"learned must be one of {LEARNED_KINDS}, got {cfg.learned!r}")
    for name, lo in (("learned_width", 1), ("learned_depth", 0)):
        v = getattr(cfg, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    v = cfg.learned_lr
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise ValueError(f"learned_lr must be a positive number, got {v!r}")
    if cfg.protocol != "joint":
        raise ValueError("--learned trains with protocol 'joint' only")


def start_network(cfg, params=None):
    """The untrained network of `cfg` (None without --learned): the features and scales of
    the layer of cfg.dims (planar, or the 3-D layer's) on the emulator's model `params`
    (default cfg.params()), hidden weights drawn from fold_in(PRNGKey(seed), 1), the last
    layer zero (it starts as no network at all)."""
    if cfg.learned is None:
        return None
    import jax
    params = cfg.params() if params is None else params
    key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 1)
    return je.LearnedFeedforward.for_dims(cfg.dims, params, key=key, width=cfg.learned_width,
                                          depth=cfg.learned_depth)


def split_learned(numeric: dict):
    """(numeric options without the network, the network or None)."""
    numeric = dict(numeric)
    return numeric, numeric.pop("learned", None)
