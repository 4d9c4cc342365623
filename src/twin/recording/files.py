"""One .rrd file being written (explicit stream, stored blueprint, atomic rename) and the small
helpers every kind of recording writes with: timelines, colours, series, markdown tables.

Every recording names the timeline its first views read on; the stored blueprint opens the time
panel on it. A tab whose views read on another timeline says so in its title (`timeline_tab`).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import uuid
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from twin.core.design import UNITS
from twin.core.errors import InputError, TwinError
from twin.core.output import atomic_write_bytes, check_writable, default_file_mode, rename_target

APP_ID = "twin"
SIM_TIMELINE = "sim_time"
GEN_TIMELINE = "generation"
MEAS_TIMELINE = "time"
SWEEP_TIMELINE = "designs"  # a sweep: how many designs it had run (its recording: all of them)

GREY = (150, 150, 150, 255)
RED = (220, 40, 40, 255)
BLUE = (40, 90, 220, 255)


class RecordingError(TwinError):
    """A recording that could not be written completely (the file is then not created)."""


def stored_blueprint(layout: rrb.Container, timeline: str) -> rrb.Blueprint:
    """The layout as the viewer opens it, for a file and for a live view alike: the time panel on
    `timeline`, folded to its play bar; the blueprint and selection panels folded away."""
    return rrb.Blueprint(layout, rrb.TimePanel(timeline=timeline, state="collapsed"),
                         rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"))


class RrdFile:
    """One .rrd file being written: explicit stream, the blueprint (layout, and the time panel on
    `timeline`) stored, then moved into place on success: a regular file (or a new one) by an
    atomic rename of the finished temporary file, anything else (a FIFO, a device) by writing the
    finished bytes into it (twin.core.output.atomic_write_bytes)."""

    def __init__(self, path: str | Path, what: str, layout: rrb.Container, timeline: str, name: str):
        self.path = check_path(path, what)
        self.target = rename_target(self.path)  # None: written in place, never replaced
        blueprint = stored_blueprint(layout, timeline)
        where = self.target.parent if self.target is not None else None  # None: the system's temporary folder
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=where)
        except OSError as e:
            raise RecordingError(f"cannot write recording {str(self.path)!r}: {e.strerror}") from None
        os.fchmod(fd, default_file_mode())
        os.close(fd)
        self.tmp = Path(tmp)
        self.rec = rr.RecordingStream(APP_ID, recording_id=uuid.uuid4())
        self.rec.save(self.tmp, default_blueprint=blueprint)
        self.rec.send_recording_name(name)

    def __enter__(self) -> rr.RecordingStream:
        return self.rec

    def __exit__(self, kind, value, tb):
        try:
            self.rec.flush()
            self.rec.disconnect()
            if kind is None:
                _check_complete(self.tmp, self.path)
                if self.target is not None:
                    os.replace(self.tmp, self.target)
                else:
                    atomic_write_bytes(self.path, self.tmp.read_bytes())
        except OSError as e:
            raise RecordingError(f"cannot write recording {str(self.path)!r}: {e.strerror or e}") from None
        finally:
            self.tmp.unlink(missing_ok=True)
        return False


def _check_complete(tmp: Path, path: Path) -> None:
    """The rerun file sink reports write errors only in its log: read the file back to be sure."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # RrdReader warns (not raises) about a file without footer
        try:
            ok = bool(RrdReader(str(tmp)).recordings())
        except Exception as e:  # noqa: BLE001 - any failure to read back means an incomplete file
            raise RecordingError(f"recording {str(path)!r} could not be completed: {' '.join(str(e).split())}") \
                from None
    if not ok:
        raise RecordingError(f"recording {str(path)!r} could not be completed: no recording in the file")


def check_path(path: str | Path, what: str = "recording") -> Path:
    """Fail early (before any simulation) unless path is a writable file name ending in .rrd."""
    p = check_writable(path, what)
    if p is None:
        raise InputError(f"{what}: no path given")
    if p.suffix != ".rrd":
        raise InputError(f"{what} path {str(p)!r} must end in .rrd (the rerun viewer opens files by extension)")
    return p


def open_viewer(path: str | Path) -> subprocess.Popen:
    """Open a finished recording in the rerun viewer, detached (the `rerun` binary from rerun-sdk)."""
    return subprocess.Popen([sys.executable, "-m", "rerun", str(path)], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def viewer_command(path: str | Path) -> str:
    """The command that opens a recording, as it works when typed: the rerun beside this Python
    (relative to the working directory when it lies below it, e.g. .venv/bin/rerun), else
    `python -m rerun`. No activated venv is needed."""
    exe = Path(sys.executable)
    rerun = exe.with_name("rerun")
    if rerun.is_file():
        try:
            tool = str(rerun.relative_to(Path.cwd()))
        except ValueError:
            tool = str(rerun)
    else:
        tool = f"{exe} -m rerun"
    return f"{tool} {path}"


def written(path: str | Path) -> str:
    """The line the commands print after writing a recording."""
    return f"recording written to {path} (open it with: {viewer_command(path)})"


# -- small helpers ---------------------------------------------------------------------------------

def timeline_tab(title: str, timeline: str) -> str:
    """Title of a tab whose views read on `timeline` rather than the one the recording opens on."""
    return f"{title} (timeline: {timeline})"


def duration_column(t: np.ndarray, timeline: str) -> rr.TimeColumn:
    """Time column: seconds on the sim_time/time timelines, integers on the generation and designs
    timelines."""
    if timeline in (GEN_TIMELINE, SWEEP_TIMELINE):
        return rr.TimeColumn(timeline, sequence=np.asarray(t, np.int64))
    return rr.TimeColumn(timeline, duration=np.asarray(t, float))


def log_series(rec, path: str, t, values, names_: Sequence[str] | str, colors, timeline: str,
               width: float = 1.5, points: bool = False) -> None:
    """A whole time series (n,) or (n, k) in one send_columns call, with its styling logged
    statically; `points` marks every sample too (a series of one sample has no line to draw)."""
    values = np.asarray(values, float)
    labels = [names_] if isinstance(names_, str) else list(names_)
    rec.log(path, rr.SeriesLines(names=labels, widths=[width] * len(labels), colors=colors), static=True)
    if points:
        rec.log(path, rr.SeriesPoints(names=labels, colors=colors, marker_sizes=[2.0 * width] * len(labels)),
                static=True)
    rec.send_columns(path, indexes=[duration_column(t, timeline)], columns=rr.Scalars.columns(scalars=values))


def values_of(design, what: str = "design") -> dict[str, float]:
    """A design as {variable name: value}: a mapping, or anything with `as_dict()` (a `Design`)."""
    d = design.as_dict() if hasattr(design, "as_dict") else design
    if not isinstance(d, Mapping) or not d:
        raise InputError(f"{what} must be a non-empty mapping of variable names to values, got {type(d).__name__}")
    try:
        return {str(k): float(v) for k, v in d.items()}
    except (TypeError, ValueError):
        raise InputError(f"{what} values must be numbers, got {dict(d)!r}") from None


def unit_of(name: str, units: Mapping[str, str] | None = None) -> str:
    """A variable's unit: from `units`, else twin.core.design.UNITS for the paper's names, else none."""
    return (units or {}).get(name, UNITS.get(name, ""))


def label_of(name: str, units: Mapping[str, str] | None = None) -> str:
    """"name [unit]", or the bare name of a unitless variable."""
    u = unit_of(name, units)
    return f"{name} [{u}]" if u else name

def _fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "pass" if v else "FAIL"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return "NaN" if not math.isfinite(v) else f"{v:.6g}"
    return str(v)


def md_table(rows: Mapping[str, object], head=("name", "value")) -> str:
    lines = [f"| {head[0]} | {head[1]} |", "|---|---|"]
    lines += [f"| {k} | {_fmt(v)} |" for k, v in rows.items()]
    return "\n".join(lines)

