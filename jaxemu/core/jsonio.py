"""JSON helpers shared by every file jaxemu writes: atomic writes and the spelling of
non-finite numbers (docs/model.md section 13: an infinite value is the string "inf")."""
from __future__ import annotations

import json
import math
import os
import tempfile

__all__ = ["write_atomic", "write_json_atomic", "json_number", "from_json_number"]


def write_atomic(path: str, write, *, binary: bool = False, suffix: str = "") -> None:
    """Write a file so that `path` is always either the old or the new file: `write(f)` fills
    a temporary file in the same folder, which is fsynced and then moved over `path`
    (os.replace); on any failure the temporary file is removed."""
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix, dir=d)
    try:
        with os.fdopen(fd, "wb" if binary else "w") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json_atomic(path: str, payload: dict) -> None:
    """Write `payload` as JSON so that `path` is always either the old or the new file
    (temporary file in the same folder, fsync, os.replace). NaN/inf are refused: spell them
    with `json_number`."""
    write_atomic(path, lambda f: json.dump(payload, f, indent=1, allow_nan=False),
                 suffix=".json")


def json_number(v):
    """A float for JSON: +-inf as "inf" / "-inf", NaN as null."""
    v = float(v)
    if math.isnan(v):
        return None
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return v


def from_json_number(v):
    """Inverse of `json_number`."""
    if v is None:
        return math.nan
    if v in ("inf", "-inf"):
        return float(v)
    return float(v)
