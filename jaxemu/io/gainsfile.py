"""The gains file (docs/model.md section 9): one module reads and writes it, for the tuner, the
evaluator, Monte-Carlo and every later command.

    {"schema_version": 2,
     "mode": "paper" | "literal" | "feedback",
     "gains": {k_coll, kd_coll, ki_coll, k_roll, kd_roll, ki_roll, d, d1},   exactly these 8
     "options": {simulate keyword: JSON value, ..., "learned": {...} (optional)},
     "dims": 3 (only a 3-D file, docs/model.md section 14: "gains" then holds exactly the 15
              `Gains3D` fields),
     ... anything else under other top-level keys (config, loss_history, checkpoint, ...)}

so that `simulate(traj, Gains(**gains), params, mode=mode, **options)` reproduces the tuned
system. "learned" is a learned feed-forward's JSON form (`LearnedFeedforward.to_json`,
docs/model.md section 15), checked on reading and writing like every other option. Version 1
is the same layout without "schema_version" (files written before it was added) and is read
as is; a newer version is refused with a message naming it. Files are written atomically
(temporary file + fsync + os.replace).
"""
from __future__ import annotations

import math
import platform

import jax
import numpy as np

from ..emulation.emulator import Gains
from ..emulation.laws3d import Gains3D
from ..core.jsonio import read_json, write_json_atomic
from ..core.options import check_options
from ..emulation.laws import MODES

__all__ = ["SCHEMA_VERSION", "GainsFileError", "load_gains_file", "read_gains_file",
           "write_gains_file", "gains_payload", "write_json_atomic", "encode_tree",
           "decode_tree", "versions", "check_file_options"]

SCHEMA_VERSION = 2


class GainsFileError(ValueError):
    """An unreadable, incomplete or invalid gains file."""


def versions() -> dict:
    import optax
    from .. import __version__
    return {"jaxemu": __version__, "jax": jax.__version__, "optax": optax.__version__,
            "numpy": np.__version__, "python": platform.python_version()}


def encode_tree(tree) -> dict:
    """Leaves of a pytree as exact JSON numbers (float32 values are exact in float64)."""
    leaves = jax.tree_util.tree_leaves(tree)
    return {"leaves": [np.asarray(x).tolist() for x in leaves],
            "dtypes": [str(np.asarray(x).dtype) for x in leaves]}


def decode_tree(enc: dict, template):
    """Inverse of `encode_tree`, onto the structure of `template`."""
    treedef = jax.tree_util.tree_structure(template)
    if len(enc["leaves"]) != treedef.num_leaves:
        raise GainsFileError("checkpoint does not match this optimiser's state")
    leaves = [jax.numpy.asarray(np.asarray(v, dtype=dt)) for v, dt in
              zip(enc["leaves"], enc["dtypes"])]
    return jax.tree_util.tree_unflatten(treedef, leaves)


def check_file_options(options: dict, dims: int = 2) -> dict:
    """A gains file's options checked: the `OPTIONS` keywords (`check_options`) and
    "learned" (a `LearnedFeedforward` or its JSON form, for the layer of `dims`: a network
    of the other dimension's layer is refused). Returns the options in their JSON form
    (learned as its JSON dict)."""
    options = dict(options)
    learned = options.pop("learned", None)
    check_options(options)
    if learned is not None:
        from ..emulation.learned import layer_learned
        options["learned"] = layer_learned(learned, dims).to_json()
    return options


def gains_payload(mode: str, gains: Gains, options: dict, **extra) -> dict:
    """The file's content: schema version, mode, the 8 gains (15 and "dims": 3 for
    `Gains3D`), the simulate options, extras."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    options = check_file_options(options, 3 if isinstance(gains, Gains3D) else 2)
    clash = sorted(set(extra) & {"schema_version", "mode", "gains", "options", "dims"})
    if clash:
        raise ValueError(f"extra keys {clash} would overwrite the gains file's own")
    dims = {"dims": 3} if isinstance(gains, Gains3D) else {}
    return {"schema_version": SCHEMA_VERSION, "mode": mode, **dims,
            "gains": {k: float(v) for k, v in zip(type(gains)._fields, gains)},
            "options": options, **extra}


def write_gains_file(path: str, mode: str, gains: Gains, options: dict, **extra) -> dict:
    """Write a gains file atomically; returns the payload."""
    payload = gains_payload(mode, gains, options, **extra)
    write_json_atomic(path, payload)
    return payload


def load_gains_file(path: str) -> dict:
    """Read and validate a gains file; the payload with "gains" as `Gains` and "options".

    Raises GainsFileError (a ValueError) naming what is missing or wrong.
    """
    payload = read_json(path, "gains file", GainsFileError)
    if not isinstance(payload, dict):
        raise GainsFileError(f"gains file {path!r} must hold a JSON object")
    version = payload.get("schema_version", 1)
    if isinstance(version, bool) or version not in (1, SCHEMA_VERSION):
        raise GainsFileError(f"gains file {path!r} has schema_version {version!r}; this "
                             f"jaxemu reads versions 1 to {SCHEMA_VERSION}")
    for key in ("gains", "mode"):
        if key not in payload:
            raise GainsFileError(f"gains file {path!r} has no {key!r} entry")
    dims = payload.get("dims", 2)
    if isinstance(dims, bool) or dims not in (2, 3):
        raise GainsFileError(f"gains file {path!r}: dims must be 2 or 3, got {dims!r}")
    cls = Gains3D if dims == 3 else Gains
    g = payload["gains"]
    if not isinstance(g, dict):
        raise GainsFileError(f"gains file {path!r}: gains must be an object")
    hint = ' (3-D gains: a 3-D file needs "dims": 3)' if dims == 2 and "k_pitch" in g else ""
    missing = [k for k in cls._fields if k not in g]
    if missing:
        raise GainsFileError(f"gains file {path!r}: gains lack {missing}{hint}")
    extra = sorted(set(g) - set(cls._fields))
    if extra:
        raise GainsFileError(f"gains file {path!r}: unknown gains {extra}; exactly "
                             f"{list(cls._fields)} for dims {dims}{hint}")
    vals = []
    for k in cls._fields:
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
        check_file_options(options, dims)
    except (ValueError, TypeError) as e:
        raise GainsFileError(f"gains file {path!r}: {e}") from None
    return {**payload, "gains": cls(*vals), "options": options, "dims": dims,
            "schema_version": version}


#: The same function under the tuner's name.
read_gains_file = load_gains_file
