"""JSON helpers shared by every file jaxemu writes: atomic writes and the spelling of
non-finite numbers (docs/model.md section 13: an infinite value is the string "inf")."""
from __future__ import annotations

import json
import math
import os
import tempfile

__all__ = ["write_atomic", "write_json_atomic", "json_number", "from_json_number",
           "check_output_paths", "png_path", "write_all", "read_json"]


def read_json(path: str, what: str, error=ValueError):
    """The JSON content of `path`; an unreadable file or invalid JSON raises `error` (a
    ValueError subclass) naming `what` ("gains file", "params file"), the path and the line."""
    try:
        with open(path) as f:
            return json.load(f)
    except OSError as e:
        raise error(f"cannot read {what} {path!r}: {e.strerror}") from None
    except json.JSONDecodeError as e:
        raise error(f"{what} {path!r} is not valid JSON: {e.msg} (line {e.lineno})") from None


def check_output_paths(*, folders: tuple = (), **paths) -> None:
    """Check, before any work, that each output can be written: `paths` maps an option's
    name (json="out/a.json"; None: not asked for) to a path, and the names in `folders` are
    folders (e.g. a campaign) rather than files. A file path that is a folder, a folder path
    that is a file, a nearest existing parent that is not a folder (a regular file in the
    way) or not writable, and two options naming one path are a ValueError naming the option
    and the path. Nothing is created."""
    seen = {}
    for name, path in paths.items():
        if path is None:
            continue
        flag = "--" + name.replace("_", "-")
        full = os.path.abspath(str(path))
        if full in seen:
            raise ValueError(f"{flag} {path}: the same path as {seen[full]}")
        seen[full] = flag
        if name in folders:
            if os.path.exists(full) and not os.path.isdir(full):
                raise ValueError(f"{flag} {path}: is a file, not a folder")
        elif os.path.isdir(full):
            raise ValueError(f"{flag} {path}: is a folder, not a file")
        parent = os.path.dirname(full)
        while not os.path.exists(parent):
            parent = os.path.dirname(parent)
        if not os.path.isdir(parent):
            raise ValueError(f"{flag} {path}: {parent} is a file, not a folder")
        if not os.access(parent, os.W_OK):
            raise ValueError(f"{flag} {path}: folder {parent} is not writable")


def png_path(path: str) -> str:
    """The file a figure is written to: `path`, with ".png" added when it has no extension
    (matplotlib's own rule, made visible so that the message names the real file)."""
    return path if os.path.splitext(path)[1] else path + ".png"


def write_all(items) -> None:
    """Write several files all or none: `items` is a sequence of (path, write, binary); each
    `write(f)` fills a temporary file beside its path, and only when every one is written are
    they moved over their paths (os.replace). On any failure no path is touched."""
    done = []
    try:
        for path, write, binary in items:
            d = os.path.dirname(os.path.abspath(path))
            os.makedirs(d, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=d)
            done.append((tmp, path))
            with os.fdopen(fd, "wb" if binary else "w") as f:
                write(f)
                f.flush()
                os.fsync(f.fileno())
        for tmp, path in done:
            os.replace(tmp, path)
    finally:
        for tmp, _ in done:
            if os.path.exists(tmp):
                os.unlink(tmp)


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
