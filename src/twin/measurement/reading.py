"""Reading a record from CSV: columns, units, sample rate, uneven or missing samples."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
from scipy import interpolate

from twin.core.csvfile import number_table, read_rows
from twin.core.errors import InputError
from twin.measurement.damage import inspect_samples
from twin.measurement.record import COLUMNS, Record, UNITS


UNEVEN_TOLERANCE = 0.01  # a time step more than 1 % off the median one makes the record uneven
MAX_RESAMPLE_GAP = 2.0  # resampling bridges steps of up to 2 median steps, not missing stretches


def check_increasing(t: np.ndarray, where: str) -> None:
    """InputError naming the first time stamp of a CSV (header on line 1, a sample a line) that is not
    after the one before it."""
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        k = int(back[0])
        raise InputError(f"{where}: time stamps must increase: line {k + 3} (t = {t[k + 1]:.6g} s) is not "
                         f"after line {k + 2} (t = {t[k]:.6g} s)")


def _uniform(t: np.ndarray, where: str, resample: bool) -> tuple[np.ndarray | None, str]:
    """None if t is uniform; otherwise the uniform grid to resample onto (or an InputError)."""
    dt = np.diff(t)
    step = float(np.median(dt))
    worst = float(np.max(np.abs(dt - step)))
    if worst <= UNEVEN_TOLERANCE * step:
        return None, ""
    text = (f"uneven time stamps (steps {1e3 * dt.min():.4g} to {1e3 * dt.max():.4g} ms, median "
            f"{1e3 * step:.4g} ms, more than {100 * UNEVEN_TOLERANCE:g} % apart)")
    if not resample:
        raise InputError(f"{where}: {text}; refused: pass `resample=True` to interpolate onto a uniform "
                         f"{1 / step:.6g} Hz grid, or give a uniformly sampled record")
    i = int(np.argmax(dt))
    if dt[i] > MAX_RESAMPLE_GAP * step:
        raise InputError(f"{where}: {text}; refused to resample: a gap of {dt[i]:.4g} s at t = {t[i]:.6g} s "
                         f"is more than {MAX_RESAMPLE_GAP:g} median steps (missing samples)")
    n = int(math.floor((t[-1] - t[0]) / step + 1e-9)) + 1
    return t[0] + np.arange(n) * step, f"{text}; resampled by cubic spline onto {1 / step:.6g} Hz"


def read_record(path: str | Path, fs_hz: float | None = None, units: str = "m/s2",
                resample: bool = False, range_g: float | None = None, despike: bool = False) -> Record:
    """Read a record CSV (header t?, ax, ay, az), checking everything a bad file can get wrong.

    fs_hz: the sample rate; needed when there is no t column, checked against t when there is
    one. units: 'm/s2' or 'g'. resample: put uneven time stamps on a uniform grid (cubic spline)
    instead of refusing them. range_g, despike: see :func:`inspect_samples`, which checks the
    samples as read (before any resampling, which would smear a flat top or a spike).
    Raises InputError with one line naming the problem.
    """
    p = Path(path)
    where = f"record {str(p)!r}"
    if units not in UNITS:
        raise InputError(f"unknown units {units!r}; expected one of {', '.join(UNITS)}")
    if fs_hz is not None and not (math.isfinite(fs_hz) and fs_hz > 0):
        raise InputError(f"`fs_hz` must be > 0 Hz, got {fs_hz!r}")
    if not p.exists():
        raise InputError(f"{where} not found")
    if p.is_dir():
        raise InputError(f"{where} is a directory, not a CSV file")
    header, rows = read_rows(p, where)  # blank lines at the end of the file are harmless, dropped
    header = [h.lower() for h in header]
    dup = sorted({h for h in header if header.count(h) > 1 and h})
    if dup:
        raise InputError(f"{where}: duplicate column(s) {', '.join(dup)} in the header")
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise InputError(f"{where} lacks column(s) {', '.join(missing)}; found {', '.join(header) or 'none'} "
                         f"(expected a header t,ax,ay,az)")
    has_t = "t" in header
    if not has_t and fs_hz is None:
        raise InputError(f"{where} has no t column; give the sample rate with `fs_hz`")
    names = (["t"] if has_t else []) + list(COLUMNS)
    data = number_table(header, rows, names, where)
    if data.shape[0] < 2:
        raise InputError(f"{where} has {data.shape[0]} data row(s); a record needs many more")
    acc = data[:, -3:] * UNITS[units]
    note = ""
    if has_t:
        t = data[:, 0]
        check_increasing(t, where)
        grid, note = _uniform(t, where, resample)
        fs_t = (t.size - 1) / float(t[-1] - t[0])  # the mean step: exact for rounded time stamps
        if fs_hz is not None and abs(fs_t - fs_hz) > UNEVEN_TOLERANCE * fs_hz:
            raise InputError(f"{where}: `fs_hz={fs_hz:g}` Hz disagrees with the time stamps ({fs_t:.6g} Hz)")
        acc, checks = inspect_samples(t, acc, units, range_g, despike, where)
        if grid is not None:
            acc = interpolate.CubicSpline(t, acc, axis=0)(grid)
            t = grid
            fs_t = (t.size - 1) / float(t[-1] - t[0])
        fs = fs_hz if fs_hz is not None else fs_t
    else:
        fs = float(fs_hz)
        t = np.arange(acc.shape[0]) / fs
        acc, checks = inspect_samples(t, acc, units, range_g, despike, where)
    note = "; ".join(x for x in (note, checks["spikes"] if "despiked" in checks else "") if x)
    return Record(t=t, acc=acc, fs_hz=float(fs), source=str(p), note=note, units=units, checks=checks)


TRUTH_COLUMNS = ("t", "x_mm", "z_mm", "rpm")  # what `twin synth` writes beside a record


def read_truth(path: str | Path) -> dict[str, np.ndarray]:
    """Read a ground-truth CSV (header t, x_mm, z_mm, rpm, as `twin synth` writes) as
    {t (s), x, z (m), rpm}; cells may be nan (a quantity undefined there), t must be finite and
    increase strictly. Raises InputError with one line naming the problem."""
    p = Path(path)
    where = f"truth {str(p)!r}"
    if not p.is_file():
        raise InputError(f"{where} not found" if not p.exists() else f"{where} is not a file")
    try:
        with p.open(newline="", encoding="utf-8-sig") as fh:
            rows = [r for r in csv.reader(fh) if any(c.strip() for c in r)]
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise InputError(f"cannot read {where}: {getattr(e, 'strerror', None) or e}") from None
    if not rows:
        raise InputError(f"{where} is empty")
    header = [h.strip().lower() for h in rows[0]]
    missing = [c for c in TRUTH_COLUMNS if c not in header]
    if missing:
        raise InputError(f"{where} lacks column(s) {', '.join(missing)}; expected a header t,x_mm,z_mm,rpm "
                         f"(twin synth's RECORD.truth.csv)")
    data = np.empty((len(rows) - 1, len(TRUTH_COLUMNS)))
    for i, row in enumerate(rows[1:]):
        if len(row) != len(header):
            raise InputError(f"{where} line {i + 2} has {len(row)} cells; the header has {len(header)}")
        for j, name in enumerate(TRUTH_COLUMNS):
            text = row[header.index(name)].strip()
            try:
                data[i, j] = float(text)
            except ValueError:
                raise InputError(f"{where} line {i + 2}: column {name} is not a number: {text!r}") from None
    t = data[:, 0]
    if len(t) < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise InputError(f"{where}: column t must hold at least 2 finite, strictly increasing times")
    return {"t": t, "x": data[:, 1] * 1e-3, "z": data[:, 2] * 1e-3, "rpm": data[:, 3]}
