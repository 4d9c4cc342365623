"""Writing results: a regular file atomically (temp file + rename), anything else (a FIFO, a device,
"-" for standard output) in place and never replaced; JSON with NaN as null; paths checked before work."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import stat
import sys
import tempfile
from pathlib import Path

import numpy as np

from twin.core.errors import InputError


STDOUT = "-"  # the output path that names standard output, for the formats that allow it
_results: list = []  # the stream results named "-" go to, while a command has claimed standard output


def descriptor(path: str | Path) -> int | None:
    """The descriptor a path names when it is one of this process's own: 1 for "-", N for
    /dev/stdout, /dev/stderr, /dev/fd/N or /proc/self/fd/N (through any symlinks); else None. Such a
    path is written through its descriptor: reopening it would truncate what is already there."""
    if str(path) == STDOUT:
        return 1
    p = os.path.abspath(str(path))
    own = {os.path.realpath("/proc/self/fd"), f"/proc/{os.getpid()}/fd"}
    for _ in range(40):  # a symlink chain this long is a loop
        parent = os.path.realpath(os.path.dirname(p))
        if parent in own and os.path.basename(p).isdigit():
            return int(os.path.basename(p))
        p = os.path.join(parent, os.path.basename(p))
        if not os.path.islink(p):
            return None
        p = os.path.join(parent, os.readlink(p))
    return None


def names_stdout(path: str | Path | None) -> bool:
    """Whether an output path writes to standard output ("-", /dev/stdout, /dev/fd/1)."""
    return path is not None and descriptor(path) == 1


def rename_target(path: str | Path) -> Path | None:
    """The regular file a write to path replaces by a rename (the file a symlink names: the link
    stays), or None when path must be written in place: a descriptor of this process, or anything
    that exists and is not a regular file (a FIFO, a device such as /dev/null, a socket)."""
    if descriptor(path) is not None:
        return None
    target = Path(os.path.realpath(path))
    try:
        mode = os.stat(target).st_mode
    except FileNotFoundError:
        return target
    return target if stat.S_ISREG(mode) else None


def check_writable(path: str | Path | None, what: str = "output") -> Path | None:
    """Fail early (before any simulation) if path cannot be written as a file. A path that is not
    a regular file (a FIFO, a device, "-", /dev/stdout) is accepted when it can be written; it will
    be written in place, never replaced."""
    if path is None:
        return None
    p = Path(path)
    fd = descriptor(path)
    if fd is not None:
        try:
            os.fstat(fd)
        except OSError:
            raise InputError(f"{what} path {str(path)!r}: descriptor {fd} is not open") from None
        return p
    target = Path(os.path.realpath(p))
    if target.is_dir():
        raise InputError(f"{what} path {str(p)!r} is a directory, not a file")
    if target.exists() and rename_target(p) is None:  # written in place
        if not os.access(target, os.W_OK):
            raise InputError(f"{what} path {str(p)!r} is not writable")
        return p
    parent = target.parent
    if not parent.is_dir():
        shown = p.parent if str(p.parent) else Path(".")
        raise InputError(f"{what} path {str(p)!r}: directory {str(shown)!r} does not exist")
    if not os.access(parent, os.W_OK) or (target.exists() and not os.access(target, os.W_OK)):
        raise InputError(f"{what} path {str(p)!r} is not writable")
    return p


def default_file_mode() -> int:
    """The mode open() gives a new file under the current umask (mkstemp alone makes it 0600)."""
    old = os.umask(0)
    os.umask(old)
    return 0o666 & ~old


@contextlib.contextmanager
def results_on_stdout():
    """Around a command: once it calls claim_stdout, what it prints for a reader goes to stderr
    and standard output carries only the result written to "-"; restored on exit."""
    saved = sys.stdout
    try:
        yield
    finally:
        sys.stdout = saved
        _results.clear()


def claim_stdout() -> None:
    """A result goes to standard output: from now on print() writes to stderr (see results_on_stdout)."""
    if not _results:
        _results.append(sys.stdout)
        sys.stdout = sys.stderr


def _stream(fd: int):
    """The Python stream of descriptor 1 (the results' standard output, once claimed) or 2."""
    return (_results[0] if _results else sys.stdout) if fd == 1 else sys.stderr


def _write_descriptor(fd: int, data: bytes) -> None:
    if fd in (1, 2):
        stream = _stream(fd)
        stream.flush()  # what was printed before comes first
        raw = getattr(stream, "buffer", None)
        if raw is None:
            stream.write(data.decode())
        else:
            raw.write(data)
            raw.flush()
        return
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


@contextlib.contextmanager
def open_in_place(path: str | Path):
    """A text stream onto a path that is written in place (rename_target(path) is None: "-", a
    descriptor, a FIFO, a device), for results written a piece at a time; closed (not the
    process's own stdout or stderr) on exit."""
    fd = descriptor(path)
    if fd in (1, 2):
        stream = _stream(fd)
        stream.flush()
        yield stream
        stream.flush()
        return
    fh = os.fdopen(os.dup(fd), "w", newline="") if fd is not None else open(os.path.realpath(path), "w", newline="")
    with fh:
        yield fh


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write data to path. A regular file (or a new one) is replaced atomically: a temporary file
    beside it, then a rename, so readers never see half a file and a failed write leaves the old
    one; an existing file keeps its mode, a new one gets the mode open() would give it. A symlink is
    followed (the file it names is replaced, the link stays). Anything else is written in place,
    never replaced: "-" and this process's descriptors (/dev/stdout, /dev/fd/N) through the
    descriptor, a FIFO or a device (/dev/null) by opening it for writing."""
    fd = descriptor(path)
    if fd is not None:
        _write_descriptor(fd, data)
        return
    target = rename_target(path)
    if target is None:
        with open(os.path.realpath(path), "wb") as fh:
            fh.write(data)
        return
    mode = stat.S_IMODE(os.stat(target).st_mode) if target.exists() else default_file_mode()
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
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
