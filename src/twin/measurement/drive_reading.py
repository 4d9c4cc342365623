"""Reading a drive record from CSV and checking it before it is trusted: columns, numbers, time
stamps, a clipped torque, and the accelerometer's columns through the accelerometer chain's checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twin.core.csvfile import number_table, read_rows
from twin.core.errors import InputError
from twin.measurement import signals
from twin.measurement.damage import inspect_samples
from twin.measurement.drive import ACC_COLUMNS, COLUMNS, DriveRecord
from twin.measurement.reading import UNEVEN_TOLERANCE, check_increasing

MIN_SAMPLES = 50  # a record shorter than this holds no plateau
CLIP_MIN_SAMPLES = 3  # flat-top torque samples at one extreme that make a record clipped
CLIP_MIN_LEVELS = 10  # ... when that extreme lies at least 10 quanta from the torque's median
CLIP_NOISE_K = 4.0  # ... entered and left by steps 4 noise RMS beyond a smooth crest's
FLOAT_REL = 1e-8  # differences below this of the largest |value| are the CSV's decimal rounding


def _quantum(x: np.ndarray) -> float:
    u = np.unique(x)
    d = np.diff(u)
    d = d[d > FLOAT_REL * max(1.0, float(np.max(np.abs(u))))]
    return float(d.min()) if d.size else 0.0


def torque_clipping(t: np.ndarray, torque: np.ndarray) -> list[str]:
    """Where the torque sits in flat tops at its extremes (a drive at its torque limit, or a saturated
    current sensor): descriptions such as '12 samples at +20 N m from t = 8.2 s', [] if none."""
    q = _quantum(torque)
    scale = max(1.0, float(np.max(np.abs(torque))))
    tol = max(q / 2, FLOAT_REL * scale)
    med = float(np.median(torque))
    noise = signals.noise_scale(t, torque)
    found = []
    for sign in (1, -1):
        level = sign * float(np.max(sign * torque))
        if sign * (level - med) <= max(CLIP_MIN_LEVELS * q, FLOAT_REL * scale):
            continue
        idx = signals.flat_tops(torque, level, tol, max(q, 2 * tol), CLIP_NOISE_K * noise)
        if idx.size >= CLIP_MIN_SAMPLES:
            found.append(f"{idx.size} samples in flat tops at {level:+.4g} N m, from t = {t[idx[0]]:.6g} s")
    return found


def check_drive_samples(t: np.ndarray, speed: np.ndarray, torque: np.ndarray, acc_xz: np.ndarray | None,
                        where: str) -> dict:
    """What the checks saw, or InputError: a negative speed, a clipped torque, and the accelerometer's
    columns through twin.measurement.damage.inspect_samples (units by gravity, clipping, spikes)."""
    checks = {}
    if np.any(speed < 0):
        i = int(np.flatnonzero(speed < 0)[0])
        raise InputError(f"{where}: speed_rpm is negative at t = {t[i]:.6g} s ({speed[i]:g}); a drive record reads "
                         f"the drum spinning forward")
    clipped = torque_clipping(t, torque)
    if clipped:
        raise InputError(f"{where}: torque_Nm is clipped (the drive at its torque limit, or its current sensor "
                         f"saturated): {' and '.join(clipped)}; the ripple and the inertia read wrong: record "
                         f"with the drive inside its limits")
    checks["torque"] = "no flat tops at the extremes"
    if acc_xz is not None:
        acc = np.column_stack([acc_xz[:, 0], np.zeros(t.size), acc_xz[:, 1]])
        _, seen = inspect_samples(t, acc, "m/s2", None, False, where)
        checks["accelerometer"] = "; ".join(f"{k}: {v}" for k, v in seen.items() if isinstance(v, str))
    return checks


def read_drive_record(path: str | Path) -> DriveRecord:
    """Read a drive record CSV (header t, speed_rpm, torque_Nm, optionally ax and az), checking what a
    bad file can get wrong. Raises InputError with one line naming the problem."""
    p = Path(path)
    where = f"record {str(p)!r}"
    if not p.exists():
        raise InputError(f"{where} not found")
    if p.is_dir():
        raise InputError(f"{where} is a directory, not a CSV file")
    header, rows = read_rows(p, where)
    header = [h.lower() for h in header]
    lowered = {c.lower(): c for c in COLUMNS + ACC_COLUMNS}
    dup = sorted({h for h in header if header.count(h) > 1 and h})
    if dup:
        raise InputError(f"{where}: duplicate column(s) {', '.join(dup)} in the header")
    known = [c.lower() for c in COLUMNS + ACC_COLUMNS] + ["ay"]
    unknown = [h for h in header if h not in known]
    if unknown:
        raise InputError(f"{where} has column(s) {', '.join(unknown)} that a drive record does not define; its "
                         f"columns are t, speed_rpm, torque_Nm and optionally ax, az (ay is accepted, not used)")
    missing = [c for c in COLUMNS if c.lower() not in header]
    if missing:
        raise InputError(f"{where} lacks column(s) {', '.join(missing)}; found {', '.join(header) or 'none'} "
                         f"(expected a header t,speed_rpm,torque_Nm, with ax,az optional)")
    acc_given = [c for c in ACC_COLUMNS if c in header]
    if len(acc_given) == 1:
        raise InputError(f"{where} has {acc_given[0]} but not {({'ax', 'az'} - set(acc_given)).pop()}: the tub "
                         f"accelerometer needs both ax and az")
    names = [c.lower() for c in COLUMNS] + (list(ACC_COLUMNS) if acc_given else [])
    data = number_table(header, rows, names, where, lowered)
    if data.shape[0] < MIN_SAMPLES:
        raise InputError(f"{where} has {data.shape[0]} data row(s); a drive record needs at least {MIN_SAMPLES} "
                         f"(a plateau of several drum turns)")
    t = data[:, 0]
    check_increasing(t, where)
    dt = np.diff(t)
    step = float(np.median(dt))
    if float(np.max(np.abs(dt - step))) > UNEVEN_TOLERANCE * step:
        raise InputError(f"{where}: uneven time stamps (steps {1e3 * dt.min():.4g} to {1e3 * dt.max():.4g} ms, "
                         f"median {1e3 * step:.4g} ms, more than {100 * UNEVEN_TOLERANCE:g} % apart): give a "
                         f"uniformly sampled record")
    fs = (t.size - 1) / float(t[-1] - t[0])
    acc = data[:, 3:5] if acc_given else None
    checks = check_drive_samples(t, data[:, 1], data[:, 2], acc, where)
    return DriveRecord(t=t, speed_rpm=data[:, 1], torque_Nm=data[:, 2], fs_hz=float(fs), acc_xz=acc,
                       source=str(p), checks=checks)
