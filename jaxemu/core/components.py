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
import functools

import jax
import numpy as np

__all__ = ["component", "static", "check_finite", "is_concrete", "leaf_paths",
           "register_pytree_dataclass", "check_registration"]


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
    init = {f.name for f in fields if f.init}
    if set(data_fields) & set(meta_fields):
        raise ValueError(f"{cls.__name__}: data_fields and meta_fields overlap: "
                         f"{sorted(set(data_fields) & set(meta_fields))}")
    if {*data_fields, *meta_fields} != init:
        raise ValueError(f"{cls.__name__}: data_fields and meta_fields must hold every "
                         f"dataclass field with init=True and only them (missing "
                         f"{sorted(init - {*data_fields, *meta_fields})}, unexpected "
                         f"{sorted({*data_fields, *meta_fields} - init)})")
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


@functools.lru_cache(maxsize=None)
def _registered_by_register_dataclass(cls) -> bool:
    """True when `cls`'s treedef compares equal to that of a stand-in class with the same
    fields registered by `jax.tree_util.register_dataclass`: only a class registered that
    way does (the JAX defect of the module docstring; False once JAX fixes it)."""
    names = [f.name for f in dataclasses.fields(cls)]
    probe = dataclasses.make_dataclass("_Probe", names, frozen=True)
    jax.tree_util.register_dataclass(probe, data_fields=names, meta_fields=[])
    x, y = object.__new__(cls), probe(*([0.0] * len(names)))
    for n in names:
        object.__setattr__(x, n, 0.0)
    try:
        a, b = jax.tree_util.tree_structure(x), jax.tree_util.tree_structure(y)
    except Exception:
        return False
    return a == b


def check_registration(obj, name: str):
    """TypeError when the dataclass object `obj` (a user's law, controller, disturbance,
    scenario) is registered by `jax.tree_util.register_dataclass`, whose treedefs let jit
    run another class's program (module docstring). Returns `obj`."""
    cls = type(obj)
    if (dataclasses.is_dataclass(cls) and dataclasses.fields(cls)
            and _registered_by_register_dataclass(cls)):
        raise TypeError(
            f"{name} {cls.__name__} is registered by jax.tree_util.register_dataclass, whose "
            f"treedefs of different classes with the same fields compare equal in this JAX, "
            f"so jit could run another class's compiled program: register it with "
            f"jaxemu.component or jaxemu.register_pytree_dataclass instead")
    return obj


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
    TypeError; a dataclass `tree` registered by `jax.tree_util.register_dataclass` raises
    TypeError (`check_registration`). Returns `tree`.
    """
    check_registration(tree, name)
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
