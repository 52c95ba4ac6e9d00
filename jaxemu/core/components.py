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

Registration goes through `register_pytree_dataclass`, never `jax.tree_util.register_dataclass`
directly: in the JAX this project runs on (0.10.2), two treedefs of *different* classes
registered by `register_dataclass` with the same field names compare equal while their
hashes differ (`tree_structure(PaperLaw(g)) == tree_structure(LiteralLaw(g))`), which breaks
the hash/equality contract of jit's caches: a call could, now and then and depending on
memory addresses, run the program compiled for a sibling class (seen: `mode="literal"`
running the paper law's program; a 3-D run flying another law). `register_pytree_dataclass`
registers the same flatten/unflatten with `register_pytree_with_keys`, whose treedefs
compare the class.

`check_finite(tree, name)` is the eager boundary check shared by every public entry point:
a concrete non-finite leaf raises ValueError naming its field before anything compiles.
"""
from __future__ import annotations

import dataclasses

import jax
import numpy as np

__all__ = ["component", "static", "check_finite", "is_concrete", "leaf_paths",
           "register_pytree_dataclass"]


def static(default=dataclasses.MISSING, **kw):
    """A static (compile-time) field of a `component`: hashable, never traced."""
    metadata = {**kw.pop("metadata", {}), "static": True}
    return dataclasses.field(default=default, metadata=metadata, **kw)


def register_pytree_dataclass(cls, data_fields=None, meta_fields=None):
    """Register the dataclass `cls` as a pytree as `jax.tree_util.register_dataclass` does
    (data fields are leaves under `GetAttrKey` paths, meta fields static, unflatten calls
    `cls(**fields)`; by default fields with `static` metadata are meta), but through
    `register_pytree_with_keys`, so that treedefs of different classes never compare equal
    (see the module docstring). Usable as a decorator; returns `cls`."""
    fields = dataclasses.fields(cls)
    if data_fields is None:
        data_fields = [f.name for f in fields if not f.metadata.get("static")]
    if meta_fields is None:
        meta_fields = [f.name for f in fields if f.metadata.get("static")]
    data_fields, meta_fields = tuple(data_fields), tuple(meta_fields)
    keys = tuple(jax.tree_util.GetAttrKey(n) for n in data_fields)

    def flatten_with_keys(x):
        return (tuple(zip(keys, (getattr(x, n) for n in data_fields))),
                tuple(getattr(x, n) for n in meta_fields))

    def flatten(x):
        return (tuple(getattr(x, n) for n in data_fields),
                tuple(getattr(x, n) for n in meta_fields))

    def unflatten(meta, data):
        return cls(**dict(zip(meta_fields, meta)), **dict(zip(data_fields, data)))

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls


def component(cls):
    """Make `cls` a frozen dataclass registered as a pytree; `static()` fields are metadata."""
    if not dataclasses.is_dataclass(cls) or "__dataclass_fields__" not in cls.__dict__:
        cls = dataclasses.dataclass(frozen=True)(cls)
    return register_pytree_dataclass(cls)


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
