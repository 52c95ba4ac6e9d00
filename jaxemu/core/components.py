"""Components: small immutable pytree objects with `init` and `step` and explicit state.

A component is a frozen dataclass registered as a JAX pytree. Its numbers are leaves (a new
value never recompiles) and its configuration is static (`static()` fields: a mode, a step
size, a flag; part of the compiled program's identity, validated eagerly):

    @jaxemu.component
    class Lowpass:
        tau: float                         # leaf [s]
        dt: float = jaxemu.static(0.01)    # static [s]

        def init(self, x_s0, params):
            return x_s0.h
        def step(self, state, t, x_s, params):
            ...

`check_finite(tree, name)` is the eager boundary check shared by every public entry point:
a concrete non-finite leaf raises ValueError naming its field before anything compiles.
"""
from __future__ import annotations

import dataclasses

import jax
import numpy as np

__all__ = ["component", "static", "check_finite", "is_concrete", "leaf_paths"]


def static(default=dataclasses.MISSING, **kw):
    """A static (compile-time) field of a `component`: hashable, never traced."""
    metadata = {**kw.pop("metadata", {}), "static": True}
    return dataclasses.field(default=default, metadata=metadata, **kw)


def component(cls):
    """Make `cls` a frozen dataclass registered as a pytree; `static()` fields are metadata."""
    if not dataclasses.is_dataclass(cls) or "__dataclass_fields__" not in cls.__dict__:
        cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    data = [f.name for f in fields if not f.metadata.get("static")]
    meta = [f.name for f in fields if f.metadata.get("static")]
    return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)


def is_pytree_object(x) -> bool:
    """True when `x` is a registered pytree node (its numbers are leaves), not a leaf."""
    leaves = jax.tree_util.tree_leaves(x)
    return not (len(leaves) == 1 and leaves[0] is x)


def is_concrete(x) -> bool:
    """True when no leaf of `x` is a tracer (so it can be checked eagerly)."""
    return not any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(x))


def leaf_paths(tree, name: str):
    """[(dotted path, leaf)] of a pytree, paths prefixed by `name` (e.g. 'gains.k_coll')."""
    out = []
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        p = jax.tree_util.keystr(path, simple=True, separator=".")
        out.append((f"{name}.{p}" if p else name, leaf))
    return out


def check_finite(tree, name: str, allow_inf: tuple = ()):
    """Raise ValueError naming the first concrete leaf of `tree` that is NaN or +-inf.

    Tracers are skipped (inside jit/vmap/grad they come back as a rollout status instead).
    Paths ending in one of `allow_inf` may be +-inf (not NaN). Non-numeric leaves raise
    TypeError. Returns `tree`.
    """
    for path, leaf in leaf_paths(tree, name):
        if isinstance(leaf, jax.core.Tracer) or leaf is None:
            continue
        if isinstance(leaf, jax.Array) and not jax.numpy.issubdtype(leaf.dtype, jax.numpy.inexact):
            continue                                    # PRNG keys, integer and bool leaves
        try:
            a = np.asarray(leaf)
        except (TypeError, ValueError):
            raise TypeError(f"{path} must be a number or array, got {leaf!r}") from None
        if a.dtype.kind not in "fc":
            if a.dtype.kind in "biu":
                continue
            raise TypeError(f"{path} must be a number or array, got {leaf!r}")
        if np.any(np.isnan(a)) or (not np.all(np.isfinite(a))
                                   and not path.endswith(tuple(allow_inf))):
            raise ValueError(f"{path} must be finite, got {leaf!r}")
    return tree
