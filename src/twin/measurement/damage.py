"""Checking a record before it is trusted: unit mistakes, clipping and spikes, refused by name."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from twin.core.errors import InputError
from twin.measurement import signals
from twin.measurement.record import COLUMNS, Record, STANDARD_G, UNITS


# Record checks (check_record; docs/measurement.md, "Damaged records", gives the measurements behind them)
GRAVITY_BAND = 0.15  # |mean a| within 15 % of 1 g expressed in the other unit: a unit mistake
SPIKE_K = 8.0  # a spike departs from its neighbours by more than 8 local noise scales
SPIKE_WINDOW_S = 1.0  # ... the local scale: a moving MAD over 1 s
SPIKE_FLOOR_QUANTA = 0.5  # ... at least half a quantisation step (so 4 steps at SPIKE_K = 8)
SPIKE_FLOOR_REL = 1e-3  # ... and 1e-3 of the axis's spread (a noiseless record has a scale of 0)
MAX_SPIKE_FRACTION = 0.01  # --despike mends at most 1 % of the samples; more is not a glitch
PULSE_OVER_STEP = 1.25  # a spike or burst no taller than 1.25 x its axis's largest step is the machine's own
MIN_DAMAGE_M_S2 = 1.0  # ... and one departing by 1 m/s^2 (0.1 g) or less is no damage
FLOAT_REL = 1e-8  # differences below 1e-8 of the largest |value| are the CSV's decimal rounding
CLIP_MIN_SAMPLES = 3  # flat-top samples at one extreme that make a record clipped
CLIP_MIN_LEVELS = 10  # ... when that extreme lies at least 10 quanta from the axis's median
CLIP_NOISE_K = 4.0  # ... and is entered and left by steps 4 noise RMS beyond what a smooth crest allows
RANGE_TOLERANCE = 1e-3  # --range: a sample within 0.1 % of full scale (or a quantum) sits at it


def _levels(v_m_s2: float) -> str:
    return f"{v_m_s2:+.4g} m/s^2 ({v_m_s2 / STANDARD_G:+.4g} g)"


def _quantum(x: np.ndarray) -> float:
    """The smallest gap between distinct values of x (its quantisation step when it has one),
    ignoring gaps below FLOAT_REL of its largest |value| (the decimal rounding of a CSV)."""
    u = np.unique(x)
    d = np.diff(u)
    d = d[d > FLOAT_REL * max(1.0, float(np.max(np.abs(u))))]
    return float(d.min()) if d.size else 0.0


def _units_check(acc: np.ndarray, units: str, where: str) -> str:
    """Gravity as a yardstick: the mean of the raw acceleration over a record is gravity plus the
    sensor's bias (the tub's own acceleration averages to nearly 0 over a record: its velocity
    starts and ends near 0), so its magnitude is 9.81 m/s^2 when the sensor feels gravity."""
    g = float(np.linalg.norm(acc.mean(axis=0)))
    read = g / UNITS[units]  # the magnitude in the file's own numbers
    seen = f"|mean a| = {g:.4g} m/s^2 = {g / STANDARD_G:.3f} g"
    if units == "m/s2" and abs(read - 1.0) <= GRAVITY_BAND:
        raise InputError(f"{where} looks like it is in g, not m/s^2: gravity reads {read:.3f} (|mean a| over the "
                         f"record; 9.81 in m/s^2); pass `units='g'`")
    if units == "g" and abs(read / STANDARD_G - 1.0) <= GRAVITY_BAND:
        raise InputError(f"{where} looks like it is in m/s^2, not g: gravity reads {read:.3f} (|mean a| over the "
                         f"record; 1.00 in g); leave out `units='g'` (the default is m/s2)")
    if abs(g / STANDARD_G - 1.0) <= GRAVITY_BAND:
        return f"gravity seen ({seen}): units {units} consistent"
    if g < GRAVITY_BAND * STANDARD_G:
        return f"no gravity in the record ({seen}): units not checked"
    return f"{seen} is neither about 0 nor 1 g: units not confirmed"


def spike_floor(x: np.ndarray) -> float:
    """The smallest noise scale the spike check assumes on an axis (see SPIKE_FLOOR_*)."""
    lo, hi = np.percentile(x, [0.1, 99.9])
    return max(SPIKE_FLOOR_QUANTA * _quantum(x), SPIKE_FLOOR_REL * float(hi - lo),
               FLOAT_REL * max(1.0, float(np.max(np.abs(x)))))


def axis_spikes(t: np.ndarray, x: np.ndarray) -> signals.Spikes:
    """What signals.find_spikes flags on one axis with the record checks' settings."""
    return signals.find_spikes(t, x, SPIKE_K, SPIKE_WINDOW_S, spike_floor(x))


def pulse_allowance(spikes: signals.Spikes) -> float:
    """How far (m/s^2) a spike or burst on an axis may depart and still be the machine's own:
    PULSE_OVER_STEP times the largest step on that axis, at least MIN_DAMAGE_M_S2. A friction
    damper steps the acceleration at each reversal (its force swings by 2F), and one that sticks
    for a sample or two makes a pulse no taller than that swing (docs/measurement.md, "Damaged records")."""
    return max(MIN_DAMAGE_M_S2, PULSE_OVER_STEP * max(spikes.step_heights, default=0.0))


def _clipping(t: np.ndarray, x: np.ndarray, keep: np.ndarray, range_g: float | None, name: str,
              where: str) -> list[str]:
    """Where x sits at a saturated extreme: [] or descriptions such as '812 samples in flat tops at
    +19.61 m/s^2 (+2 g) from t = 2.29 s'."""
    q = _quantum(x)
    scale = max(1.0, float(np.max(np.abs(x))))
    tol = max(q / 2, FLOAT_REL * scale)
    found = []
    if range_g is not None:
        full = range_g * STANDARD_G
        tol_r = max(q, RANGE_TOLERANCE * full)
        out = np.flatnonzero(np.abs(x) > full + tol_r)
        if out.size:
            i = int(out[np.argmax(np.abs(x[out]))])
            raise InputError(f"{where}: {name} reaches {_levels(x[i])} at t = {t[i]:.6g} s, beyond the sensor's "
                             f"+-{range_g:g} g full scale (`range_g`): check `range_g` and `units`")
        for sign in (1, -1):
            at = np.flatnonzero(keep & (sign * x >= full - tol_r))
            if at.size:
                found.append(f"{at.size} sample(s) at {_levels(sign * full)}, the full scale, from t = {t[at[0]]:.6g} s")
        return found
    med = float(np.median(x[keep]))
    noise = signals.noise_scale(t, x)
    for sign in (1, -1):
        level = sign * float(np.max(sign * x[keep]))
        if sign * (level - med) <= max(CLIP_MIN_LEVELS * q, FLOAT_REL * scale):
            continue  # the axis barely moves: a repeated extreme there is quantisation, not saturation
        idx = signals.flat_tops(x, level, tol, max(q, 2 * tol), CLIP_NOISE_K * noise)
        if idx.size >= CLIP_MIN_SAMPLES:
            found.append(f"{idx.size} samples in flat tops at {_levels(level)}, from t = {t[idx[0]]:.6g} s")
    return found


def inspect_samples(t: np.ndarray, acc: np.ndarray, units: str = "m/s2", range_g: float | None = None,
                    despike: bool = False, where: str = "record") -> tuple[np.ndarray, dict]:
    """Check raw samples (t, acc in m/s^2 as read in `units`) for the damage that the chain would
    turn into a plausible wrong number, in this order:

    units    gravity seen as |mean a| of about 1 in a record read as m/s^2 (a file in g), or of about
             9.81 in one read as g, is refused (within GRAVITY_BAND); a record without gravity is
             not checked (said in the result);
    clipping a saturated sensor: flat tops (signals.flat_tops) of CLIP_MIN_SAMPLES or more samples at
             an axis's extreme, or with range_g (the sensor's full scale, g) any sample at it
             (within RANGE_TOLERANCE) and none beyond it; refused;
    spikes   single samples far from their neighbours (signals.find_spikes, SPIKE_K local noise
             scales): refused, or with despike replaced by their neighbours' cubic prediction (and
             listed); stretches of outliers that are not single samples are refused either way.
             Steps (a force changing at once) are kept, and so are spikes and stretches no taller
             than :func:`pulse_allowance` (a friction damper sticking); both are listed.

    Returns (acc, checks): acc with any spikes mended, checks what each check saw (for the output).
    Raises InputError with one line naming the problem and what to do.
    """
    if range_g is not None and not (math.isfinite(range_g) and range_g > 0):
        raise InputError(f"`range_g` must be > 0 g, got {range_g!r}")
    checks = {"units": _units_check(acc, units, where)}
    if t.size < 5:
        return acc, {**checks, "clipping": "not checked (too few samples)", "spikes": "not checked"}
    spikes = [axis_spikes(t, acc[:, j]) for j in range(3)]
    allowed = [pulse_allowance(sp) for sp in spikes]
    spikes = [sp.taller_than(a) for sp, a in zip(spikes, allowed)]
    clipped = []
    for j, name in enumerate(COLUMNS):
        keep = np.ones(t.size, bool)
        keep[spikes[j].index] = False  # a glitch is not the sensor's extreme
        found = _clipping(t, acc[:, j], keep, range_g, name, where)
        clipped += [f"{name}: {' and '.join(found)}"] if found else []
    if clipped:
        raise InputError(f"{where} is clipped (the sensor saturated): {'; '.join(clipped)}; the cut-off wave "
                         f"reads low and distorted: record with a wider sensor range")
    checks["clipping"] = (f"none at the +-{range_g:g} g full scale" if range_g is not None
                          else "no flat tops at the extremes")
    for j, name in enumerate(COLUMNS):
        if spikes[j].bursts:
            a, b = spikes[j].bursts[0]
            raise InputError(f"{where}: {name} has outliers from t = {t[a]:.6g} to {t[b]:.6g} s that are not "
                             f"single samples nor a step (a burst departing by {spikes[j].burst_peaks[0]:.4g} m/s^2, "
                             f"more than the {allowed[j]:.4g} m/s^2 a short pulse on {name} may; "
                             f"{len(spikes[j].bursts)} such stretch(es)); `despike=True` mends only isolated spikes: "
                             f"repair or cut the record")
    steps = sorted((int(i), COLUMNS[j]) for j, sp in enumerate(spikes) for i in sp.steps)
    if steps:
        checks["steps"] = (f"{len(steps)} sudden change(s) of level kept as they are (a force changing at once, "
                           f"such as the motor switched off or a friction damper reversing), the first on "
                           f"{steps[0][1]} at t = {t[steps[0][0]]:.6g} s")
    pulses = sorted((int(i), COLUMNS[j]) for j, sp in enumerate(spikes) for i in sp.pulses)
    if pulses:
        limits = ", ".join(f"{c} {a:.4g}" for c, a in zip(COLUMNS, allowed))
        checks["pulses"] = (f"{len(pulses)} short pulse(s) kept as they are (a friction damper sticking for a sample "
                            f"or two: no taller than {PULSE_OVER_STEP:g} x their axis's largest step, at least "
                            f"{MIN_DAMAGE_M_S2:g} m/s^2: {limits} m/s^2), the first on {pulses[0][1]} at "
                            f"t = {t[pulses[0][0]]:.6g} s")
    n = sum(sp.index.size for sp in spikes)
    if not n:
        checks["spikes"] = "none"
        return acc, checks
    first = min(((sp.index[0], j) for j, sp in enumerate(spikes) if sp.index.size), key=lambda p: p[0])
    i, j = int(first[0]), first[1]
    k = int(np.flatnonzero(spikes[j].index == i)[0])
    per = ", ".join(f"{COLUMNS[j]} {sp.index.size}" for j, sp in enumerate(spikes) if sp.index.size)
    what = (f"{n} single-sample spike(s) ({per}); the first on {COLUMNS[j]} at t = {t[i]:.6g} s: "
            f"{_levels(spikes[j].value[k])} where its neighbours give {_levels(spikes[j].predicted[k])}")
    if not despike:
        raise InputError(f"{where} has {what}; pass `despike=True` to replace isolated spikes by their neighbours' "
                         f"cubic prediction, or repair the record")
    if n > MAX_SPIKE_FRACTION * t.size:
        raise InputError(f"{where} has {what}: more than {100 * MAX_SPIKE_FRACTION:g} % of its samples, too many "
                         f"to be glitches; `despike=True` refuses: repair the record")
    acc = acc.copy()
    mended = []
    for j, sp in enumerate(spikes):
        acc[sp.index, j] = sp.predicted
        mended += [{"axis": COLUMNS[j], "t_s": float(t[i]), "value_m_s2": float(v), "replaced_by_m_s2": float(p)}
                   for i, v, p in zip(sp.index, sp.value, sp.predicted)]
    checks["spikes"] = f"despiked: {what}, replaced"
    checks["despiked"] = sorted(mended, key=lambda m: m["t_s"])
    return acc, checks


def check_record(record: Record, range_g: float | None = None, despike: bool = False) -> Record:
    """The record after :func:`inspect_samples` (spikes mended with despike), with what the checks
    saw in record.checks; estimate() checks an unchecked record with the defaults."""
    acc, checks = inspect_samples(record.t, record.acc, record.units, range_g, despike, f"record {record.source!r}")
    note = "; ".join(x for x in (record.note, checks["spikes"] if "despiked" in checks else "") if x)
    return dataclasses.replace(record, acc=acc, checks=checks, note=note)
