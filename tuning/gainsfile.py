"""The gains file: tuned gains, everything needed to reproduce the tuned system, and the
checkpoint a run resumes from. JSON, written atomically (temporary file + os.replace).

    {"gains": {k_coll, kd_coll, ki_coll, k_roll, kd_roll, ki_roll, d, d1}, "mode", "options",
     "protocol", "loss_history", "config", "seed", "versions", "rejected_steps",
     "checkpoint": {...}}

`options` holds every `jaxemu.simulate` keyword that differs from its default.
"""
from __future__ import annotations

import json
import os
import platform
import tempfile

import jax
import numpy as np

import jaxemu as je

from jaxemu.gainsfile import SIM_OPTIONS, GainsFileError, load_gains_file

__all__ = ["write_json_atomic", "read_gains_file", "encode_tree", "decode_tree", "versions",
           "GainsFileError"]


def versions() -> dict:
    import optax
    return {"jaxemu": je.__version__, "jax": jax.__version__, "optax": optax.__version__,
            "numpy": np.__version__, "python": platform.python_version()}


def write_json_atomic(path: str, payload: dict) -> None:
    """Write `payload` as JSON so that `path` is always either the old or the new file."""
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=d)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(payload, f, indent=1, allow_nan=False)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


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


#: Read and validate a gains file (jaxemu.gainsfile.load_gains_file).
read_gains_file = load_gains_file


def options_diff(options: dict) -> dict:
    """Only the simulate options that differ from their defaults."""
    return {k: v for k, v in options.items() if SIM_OPTIONS.get(k) != v}
