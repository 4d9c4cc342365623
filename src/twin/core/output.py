"""Writing results: atomic (temp file + rename), JSON with NaN as null, paths checked before work."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from twin.core.errors import InputError


def check_writable(path: str | Path | None, what: str = "output") -> Path | None:
    """Fail early (before any simulation) if path cannot be written as a file."""
    if path is None:
        return None
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{what} path {str(p)!r} is a directory, not a file")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"{what} path {str(p)!r}: directory {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise InputError(f"{what} path {str(p)!r} is not writable")
    return p


def default_file_mode() -> int:
    """The mode open() gives a new file under the current umask (mkstemp alone makes it 0600)."""
    old = os.umask(0)
    os.umask(old)
    return 0o666 & ~old


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write data to path via a temporary file and a rename: readers never see half a file.

    The file gets the mode an ordinary open() would give it (mkstemp alone makes it 0600).
    """
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent if str(p.parent) else ".")
    try:
        os.fchmod(fd, default_file_mode())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def jsonable(obj):
    """Plain JSON types; NaN and infinities become null (JSON has no NaN)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def write_json(path: str | Path, obj) -> None:
    atomic_write_text(path, json.dumps(jsonable(obj), indent=2) + "\n")


def write_csv(path: str | Path, columns: dict[str, np.ndarray], fmt: str = "%.9g") -> None:
    """Columns of equal length as CSV with a header row."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], float) for n in names])
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(names)
    np.savetxt(buf, data, delimiter=",", fmt=fmt)
    atomic_write_text(path, buf.getvalue())
