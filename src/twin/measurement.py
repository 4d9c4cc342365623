"""Accelerometer records: a sensor model for synthetic ones, the CSV reader, estimate and validate.

The record format (CSV with a header row): ``t`` (s, optional when the sample rate is given),
``ax``, ``ay``, ``az`` -- acceleration of the tub in m/s^2 (or g), ax across the drum axis (the
twin's x), ay along it, az vertical (z, up; it carries +1 g at rest when the sensor sees gravity).

estimate(record) runs the paper's chain (twin.signals) and returns the Table-2 measures and the
spin speed; validate(record, twin, ...) also drives the twin with the spin profile estimated from
the record and sets the twin's measures beside the measured ones (PAPER.md Table 2).
"""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy import interpolate

from twin import signals
from twin.design import Design
from twin.errors import InputError
from twin.machine import Machine
from twin.metrics import Metrics, Windows, compute_metrics
from twin.profiles import RPM, SpinProfile

if TYPE_CHECKING:  # the twin's simulation (mujoco) is imported where a function runs one
    from twin.model import TwinModel
    from twin.simulation import SimOptions, Trajectory

STANDARD_G = 9.80665  # m/s^2 per g: the unit of --units g and of the sensor range
COLUMNS = ("ax", "ay", "az")
UNITS = {"m/s2": 1.0, "g": STANDARD_G}
UNEVEN_TOLERANCE = 0.01  # a time step more than 1 % off the median one makes the record uneven
MAX_RESAMPLE_GAP = 2.0  # resampling bridges steps of up to 2 median steps, not missing stretches
NYQUIST_MARGIN = 0.8  # a spin estimate above 0.8 fs/2 is too close to Nyquist to trust (aliasing)
STEADY_TOLERANCE = 0.03  # the automatic steady window: speed within 3 % of its maximum
MIN_STEADY_S = 0.5  # a steady window: at least 0.5 s (the speed estimate's smoothing window) ...
MIN_STEADY_PERIODS = 5  # ... and 5 spin periods (_check_steady_length)
MIN_STEADY_SAMPLES = 20  # ... and 20 samples (0.5 s at 40 Hz, the slowest rate the 20 Hz low-pass allows)
MIN_CHAIN_GAIN = 0.95  # the chain may read a steady amplitude at most 5 % low (the accuracy target)
EDGE_PROBE_S = 0.5  # the stretch at each end whose signal decides whether that end cuts a turning drum
STRONG_EDGE = 0.1  # ... when its RMS exceeds this fraction of the record's largest (see _usable_span)
MAX_SIM_STEP_S = 0.005  # the twin's converged default step (scripts/convergence.py)
PROFILE_STEP_S = 0.05  # spacing of the table profile built from an estimated rpm(t)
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


# ---------------------------------------------------------------------------------------------
# Records and the sensor model
# ---------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Record:
    """An accelerometer record on a uniform grid: t (n,) s, acc (n, 3) m/s^2 as (ax, ay, az)."""

    t: np.ndarray
    acc: np.ndarray
    fs_hz: float
    source: str = "<memory>"
    note: str = ""
    units: str = "m/s2"  # the units the file was read in (acc is always m/s^2)
    checks: dict | None = None  # what check_record saw; None: not checked yet (estimate checks it)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])

    def as_dict(self) -> dict:
        return {"source": self.source, "samples": int(self.t.size), "fs_hz": self.fs_hz,
                "t_start_s": float(self.t[0]), "duration_s": self.duration_s, "units": self.units,
                "note": self.note, "checks": self.checks}


@dataclasses.dataclass(frozen=True)
class SensorModel:
    """A triaxial accelerometer and its DAQ (the paper's rig: +-10 g, 300 Hz).

    The reading of each axis is  quantise(clip(a + g_z + bias + noise)):  a the tub's acceleration,
    g_z = +GRAVITY on az when gravity is True (the sensor feels gravity; the twin simulates without
    it by default), bias a constant per axis (m/s^2), noise white Gaussian with RMS noise_m_s2 per
    axis, clip to +-range_g, quantise to 2^bits levels over the range (bits 0: no quantisation).
    """

    fs_hz: float = 300.0
    range_g: float = 10.0
    gravity: bool = True
    bias_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise_m_s2: float = 0.02
    bits: int = 16
    seed: int = 0

    def __post_init__(self):
        if not (math.isfinite(self.fs_hz) and self.fs_hz > 0):
            raise InputError(f"sample rate must be > 0 Hz, got {self.fs_hz!r}")
        if not (math.isfinite(self.range_g) and self.range_g > 0):
            raise InputError(f"sensor range must be > 0 g, got {self.range_g!r}")
        if len(self.bias_m_s2) != 3 or not all(math.isfinite(b) for b in self.bias_m_s2):
            raise InputError(f"bias must be three finite numbers (ax, ay, az), got {self.bias_m_s2!r}")
        if not (math.isfinite(self.noise_m_s2) and self.noise_m_s2 >= 0):
            raise InputError(f"noise RMS must be >= 0 m/s^2, got {self.noise_m_s2!r}")
        if isinstance(self.bits, bool) or not isinstance(self.bits, int) or not 0 <= self.bits <= 32:
            raise InputError(f"quantisation bits must be an integer in 0..32 (0: none), got {self.bits!r}")
        object.__setattr__(self, "bias_m_s2", tuple(float(b) for b in self.bias_m_s2))

    @property
    def range_m_s2(self) -> float:
        return self.range_g * STANDARD_G

    @property
    def lsb_m_s2(self) -> float:
        """Quantisation step (0 when bits is 0)."""
        return 2 * self.range_m_s2 / 2 ** self.bits if self.bits else 0.0

    def read(self, acc: np.ndarray, gravity_in_acc: bool = False) -> tuple[np.ndarray, int]:
        """Sensor readings (n, 3) in m/s^2 of true accelerations acc (n, 3), and how many clipped.

        gravity_in_acc: acc already holds gravity (a simulation run with gravity on); it is kept
        when the sensor sees gravity and taken out when it does not.
        """
        from twin.model import GRAVITY

        acc = np.asarray(acc, float)
        out = acc + np.asarray(self.bias_m_s2)
        if self.gravity != gravity_in_acc:
            out[:, 2] += GRAVITY if self.gravity else -GRAVITY
        if self.noise_m_s2 > 0:
            out += self.noise_m_s2 * np.random.default_rng(self.seed).standard_normal(out.shape)
        r = self.range_m_s2
        clipped = int(np.count_nonzero(np.abs(out) > r))
        out = np.clip(out, -r, r)
        if self.bits:
            q = self.lsb_m_s2
            out = np.clip(np.round(out / q) * q, -r, r)
        return out, clipped

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class Synthetic:
    """A synthetic record with its ground truth at the record's samples (x, z in m, rpm)."""

    record: Record
    x_m: np.ndarray
    z_m: np.ndarray
    rpm: np.ndarray
    clipped: int
    trajectory: Trajectory

    @property
    def ok(self) -> bool:
        return self.trajectory.ok


def sim_step(fs_hz: float, max_step_s: float = MAX_SIM_STEP_S) -> tuple[float, int]:
    """The simulation step for a record at fs_hz: 1 / (n fs) with the smallest n that keeps it
    at or below max_step_s, so every record sample is a simulation sample (no interpolation)."""
    n = max(1, math.ceil(1.0 / (fs_hz * max_step_s) - 1e-9))
    return 1.0 / (n * fs_hz), n


def record_step(twin: TwinModel, options: SimOptions, fs_hz: float) -> tuple[SimOptions, int]:
    """options at the simulation step for a record at fs_hz (:func:`sim_step` no longer than
    options' own step and 5 ms), and n, the simulation steps per record sample. synthesize and
    validate both simulate so: every record sample is a simulation sample."""
    dt, n = sim_step(fs_hz, min(MAX_SIM_STEP_S, options.timestep(twin)))
    return dataclasses.replace(options, timestep_s=dt), n


def synthesize(twin: TwinModel, design: Design | None = None, machine: Machine | None = None,
               profile: SpinProfile | None = None, sensor: SensorModel | None = None,
               options: SimOptions | None = None) -> Synthetic:
    """A synthetic accelerometer record of the twin through the sensor model.

    The twin is simulated at a step of 1/(n fs) no larger than options.timestep_s (and 5 ms), and
    the record takes every n-th sample: the accelerometer is read exactly at the sample instants,
    with no interpolation error. The simulated acceleration holds the spin frequency, its low
    harmonics and the 1-3 Hz suspension modes, all far below fs/2 at the rates allowed (the spin
    frequency must stay below fs/2), so point sampling is what an ideal anti-aliased DAQ records.
    """
    from twin.simulation import SimOptions, simulate

    sensor = sensor or SensorModel()
    profile = profile or SpinProfile(kind="updown", duration_s=20.0)
    options = options or SimOptions()
    top_hz = float(np.max(profile.omega(np.linspace(0, profile.duration_s, 2001)))) / (2 * math.pi)
    if top_hz >= sensor.fs_hz / 2:
        raise InputError(f"sample rate {sensor.fs_hz:g} Hz is too low for the spin frequency {top_hz:.3g} Hz "
                         f"(Nyquist: fs must exceed {2 * top_hz:.3g} Hz)")
    options, n = record_step(twin, options, sensor.fs_hz)
    traj = simulate(twin, design or twin.design, machine or twin.machine, profile, options)[0]
    idx = np.arange(0, traj.t.size, n)
    t = traj.t[idx]  # every n-th simulation sample: sample k of the record is at k / fs
    acc, clipped = sensor.read(traj.acc[idx], gravity_in_acc=bool(np.any(twin.gravity_vector(options.gravity))))
    rec = Record(t=t, acc=acc, fs_hz=sensor.fs_hz, source="synthetic")
    return Synthetic(record=rec, x_m=traj.x[idx], z_m=traj.z[idx], rpm=traj.spin[idx] / RPM,
                     clipped=clipped, trajectory=traj)


# ---------------------------------------------------------------------------------------------
# Checking a record: unit mistakes, clipping, spikes
# ---------------------------------------------------------------------------------------------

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
                         f"record; 9.81 in m/s^2); pass --units g")
    if units == "g" and abs(read / STANDARD_G - 1.0) <= GRAVITY_BAND:
        raise InputError(f"{where} looks like it is in m/s^2, not g: gravity reads {read:.3f} (|mean a| over the "
                         f"record; 1.00 in g); leave out --units g (the default is m/s2)")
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
                             f"+-{range_g:g} g full scale (--range): check --range and --units")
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
        raise InputError(f"--range must be > 0 g, got {range_g!r}")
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
                             f"{len(spikes[j].bursts)} such stretch(es)); --despike mends only isolated spikes: "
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
        raise InputError(f"{where} has {what}; pass --despike to replace isolated spikes by their neighbours' "
                         f"cubic prediction, or repair the record")
    if n > MAX_SPIKE_FRACTION * t.size:
        raise InputError(f"{where} has {what}: more than {100 * MAX_SPIKE_FRACTION:g} % of its samples, too many "
                         f"to be glitches; --despike refuses: repair the record")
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


# ---------------------------------------------------------------------------------------------
# Reading a record
# ---------------------------------------------------------------------------------------------

def _cell(text: str, line: int, column: str, where: str) -> float:
    s = text.strip()
    if not s:
        raise InputError(f"{where} line {line}: column {column} is empty")
    try:
        v = float(s)
    except ValueError:
        raise InputError(f"{where} line {line}: column {column} is not a number: {s!r}") from None
    if not math.isfinite(v):
        raise InputError(f"{where} line {line}: column {column} is {s!r} (NaN or infinite values are not allowed)")
    return v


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
        raise InputError(f"{where}: {text}; refused: pass --resample to interpolate onto a uniform "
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
        raise InputError(f"--fs must be > 0 Hz, got {fs_hz!r}")
    if not p.exists():
        raise InputError(f"{where} not found")
    if p.is_dir():
        raise InputError(f"{where} is a directory, not a CSV file")
    try:
        with p.open(newline="", encoding="utf-8-sig") as fh:  # a byte-order mark (Excel's "CSV UTF-8") is dropped
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise InputError(f"cannot read {where}: {getattr(e, 'strerror', None) or e}") from None
    while rows and not any(c.strip() for c in rows[-1]):
        rows.pop()  # trailing blank lines at the end of the file are harmless
    if not rows:
        raise InputError(f"{where} is empty")
    header = [h.strip().lower() for h in rows[0]]
    dup = sorted({h for h in header if header.count(h) > 1 and h})
    if dup:
        raise InputError(f"{where}: duplicate column(s) {', '.join(dup)} in the header")
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise InputError(f"{where} lacks column(s) {', '.join(missing)}; found {', '.join(header) or 'none'} "
                         f"(expected a header t,ax,ay,az)")
    has_t = "t" in header
    if not has_t and fs_hz is None:
        raise InputError(f"{where} has no t column; give the sample rate with --fs")
    names = (["t"] if has_t else []) + list(COLUMNS)
    cols = [header.index(c) for c in names]
    data = np.empty((len(rows) - 1, len(names)))
    for i, row in enumerate(rows[1:]):
        line = i + 2
        if not any(c.strip() for c in row):
            raise InputError(f"{where} line {line} is empty")
        if len(row) != len(header):
            raise InputError(f"{where} line {line} has {len(row)} cells; the header has {len(header)}")
        for j, (c, name) in enumerate(zip(cols, names)):
            data[i, j] = _cell(row[c], line, name, where)
    if data.shape[0] < 2:
        raise InputError(f"{where} has {data.shape[0]} data row(s); a record needs many more")
    acc = data[:, -3:] * UNITS[units]
    note = ""
    if has_t:
        t = data[:, 0]
        back = np.flatnonzero(np.diff(t) <= 0)
        if back.size:
            k = int(back[0])
            raise InputError(f"{where}: time stamps must increase: line {k + 3} (t = {t[k + 1]:.6g} s) is not "
                             f"after line {k + 2} (t = {t[k]:.6g} s)")
        grid, note = _uniform(t, where, resample)
        fs_t = (t.size - 1) / float(t[-1] - t[0])  # the mean step: exact for rounded time stamps
        if fs_hz is not None and abs(fs_t - fs_hz) > UNEVEN_TOLERANCE * fs_hz:
            raise InputError(f"{where}: --fs {fs_hz:g} Hz disagrees with the time stamps ({fs_t:.6g} Hz)")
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


# ---------------------------------------------------------------------------------------------
# Estimation
# ---------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Estimate:
    """What the chain recovers from a record.

    t (s, the record's), x_m, z_m (displacement, m; NaN outside displacement_s, the span the
    filters leave reliable: all of a record from rest to rest), rpm (NaN where invalid), valid;
    acc_filtered: the record after the chain's low-pass and high-pass (n, 3), m/s^2;
    transient_s, steady_s: the windows (record time) and whether the steady one was automatic;
    metrics: the Table-2 measures (mm, twin simulate's key names); spin: rpm_max, rpm_steady
    (mean over the steady window), valid_from_s, valid_to_s, valid_fraction; chain_gain: the
    displacement chain's gain at the steady spin frequency (1 = exact; below 1 the steady
    amplitude reads low by that factor).
    """

    record: Record
    t: np.ndarray
    x_m: np.ndarray
    z_m: np.ndarray
    rpm: np.ndarray
    valid: np.ndarray
    acc_filtered: np.ndarray
    displacement_s: tuple[float, float]
    transient_s: tuple[float, float]
    steady_s: tuple[float, float]
    steady_auto: bool
    metrics: dict
    spin: dict
    chain_gain: float
    chain: signals.DisplacementChain
    freq_chain: signals.FrequencyChain
    speed_axis: str

    def as_dict(self) -> dict:
        return {
            "record": self.record.as_dict(),
            "windows": {"transient_s": list(self.transient_s), "steady_s": list(self.steady_s),
                        "steady_automatic": self.steady_auto, "displacement_valid_s": list(self.displacement_s)},
            "metrics": self.metrics,
            "spin": self.spin,
            "chain": {**dataclasses.asdict(self.chain), "frequency": dataclasses.asdict(self.freq_chain),
                      "speed_axis": self.speed_axis, "gain_at_steady_speed": self.chain_gain},
        }

    def columns(self) -> dict[str, np.ndarray]:
        return {"t": self.t, "x_mm": 1e3 * self.x_m, "z_mm": 1e3 * self.z_m, "rpm": self.rpm}


def steady_window(t, rpm, tolerance: float = STEADY_TOLERANCE) -> tuple[float, float]:
    """The longest span of consecutive valid samples whose speed stays within tolerance of the
    record's maximum valid speed; rpm is NaN where invalid. Returns (start, end) in s."""
    t = np.asarray(t, float)
    rpm = np.asarray(rpm, float)
    ok = np.isfinite(rpm)
    if not ok.any():
        raise InputError("no valid spin-speed estimate in the record (is the drum turning?)")
    near = ok & (np.where(ok, rpm, -np.inf) >= (1.0 - tolerance) * np.nanmax(rpm))
    edges = np.diff(np.concatenate(([0], near.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    k = int(np.argmax(ends - starts))
    return float(t[starts[k]]), float(t[ends[k]])


def _check_rate(record: Record, chain: signals.DisplacementChain) -> None:
    fs = record.fs_hz
    try:
        signals.double_pass_cutoff(chain.lowpass_hz, fs, chain.lowpass_order, "lowpass")
    except ValueError:
        raise InputError(f"sample rate {fs:g} Hz is too low for the {chain.lowpass_hz:g} Hz low-pass (Nyquist: "
                         f"fs must exceed {2 * chain.lowpass_hz:g} Hz; lower --lowpass or record faster)") from None
    try:
        signals.double_pass_cutoff(chain.highpass_hz, fs, chain.highpass_order, "highpass")
    except ValueError as e:
        raise InputError(f"high-pass: {e}") from None
    if not chain.highpass_hz < chain.lowpass_hz:
        raise InputError(f"--highpass ({chain.highpass_hz:g} Hz) must be below --lowpass ({chain.lowpass_hz:g} Hz)")
    need = chain.min_samples(fs)
    if record.t.size < need:
        raise InputError(f"record is too short: {record.t.size} samples ({record.duration_s:.3g} s); the "
                         f"{chain.highpass_hz:g} Hz high-pass needs at least {need} samples ({need / fs:.3g} s)")


def _check_steady_length(st: tuple[float, float], samples: int, rpm_steady: float, auto: bool) -> None:
    """A steady amplitude is (max - min) / 2 over the window: it needs whole spin periods (a 3-sample
    window at 900 rpm reads 70-97 % low) and a steady speed needs a smoothing window of estimate."""
    periods = MIN_STEADY_PERIODS * 60.0 / rpm_steady
    need = max(MIN_STEADY_S, periods)
    length = st[1] - st[0]
    if length >= need - 1e-9 and samples >= MIN_STEADY_SAMPLES:
        return
    rule = (f"at least {need:.3g} s (the longer of {MIN_STEADY_PERIODS} spin periods at {rpm_steady:.4g} rpm, "
            f"{periods:.3g} s, and {MIN_STEADY_S:g} s) and {MIN_STEADY_SAMPLES} samples")
    if auto:
        raise InputError(f"no steady spin found: the speed stays within {100 * STEADY_TOLERANCE:g} % of its maximum "
                         f"for only {length:.3g} s ({samples} samples), and a steady window needs {rule}; "
                         f"give --steady A:B")
    raise InputError(f"steady window {st[0]:g}:{st[1]:g} s is too short: {length:.3g} s ({samples} samples), where "
                     f"a steady amplitude needs {rule}")


def _attenuation_message(chain: signals.DisplacementChain, f_hz: float, fs: float, gain: float) -> str:
    """Why the chain cannot measure a steady spin at f_hz, and which setting would."""
    head = (f"the chain reads the steady amplitude at the spin frequency {f_hz:.3g} Hz ({60 * f_hz:.4g} rpm) "
            f"{100 * (1 - gain):.0f} % low (gain {gain:.3f}, below {MIN_CHAIN_GAIN:g})")
    if f_hz > chain.highpass_hz * 3:  # the low-pass (and the trapezoid, which only a faster record helps)
        for lp in range(math.ceil(chain.lowpass_hz) + 1, math.ceil(fs / 2)):
            try:
                ok = dataclasses.replace(chain, lowpass_hz=float(lp)).gain(f_hz, fs)[0] >= MIN_CHAIN_GAIN
            except ValueError:
                break
            if ok:
                return (f"{head}: the spin is too close to the {chain.lowpass_hz:g} Hz low-pass; raise --lowpass to "
                        f"at least {lp} Hz")
        return (f"{head}: no low-pass below the Nyquist frequency {fs / 2:g} Hz passes it, and the trapezoidal "
                f"integration loses {100 * (1 - signals.trapezoid_gain(f_hz, fs) ** 2):.1f} % at this sample rate; "
                f"record faster")
    hp = math.floor(10 * chain.highpass_hz) / 10
    while hp > 0.1 and dataclasses.replace(chain, highpass_hz=hp).gain(f_hz, fs)[0] < MIN_CHAIN_GAIN:
        hp = round(hp - 0.1, 1)
    return (f"{head}: the spin is too close to the {chain.highpass_hz:g} Hz high-pass; lower --highpass to at most "
            f"{hp:g} Hz (a lower cut-off lets more drift through)")


def _usable_span(t: np.ndarray, acc_filtered: np.ndarray, fs: float, settle_s: float) -> tuple[float, float]:
    """The part of the record whose displacement the filters' edge transients leave reliable.

    An end is strong when the RMS of the filtered x and z acceleration over its first (last)
    EDGE_PROBE_S exceeds STRONG_EDGE of the record's largest such RMS (a drum still turning when
    the record starts or stops); a strong end loses settle_s, a quiet one (the drum at rest) none.
    """
    n = min(t.size, max(3, int(round(EDGE_PROBE_S * fs))))
    power = np.sum(acc_filtered[:, [0, 2]] ** 2, axis=1)
    rms = np.sqrt(np.convolve(power, np.ones(n) / n, mode="valid"))
    ref = float(rms.max())
    start = float(t[0]) + (settle_s if rms[0] > STRONG_EDGE * ref else 0.0)
    end = float(t[-1]) - (settle_s if rms[-1] > STRONG_EDGE * ref else 0.0)
    return start, end


def _window(name: str, w, t: np.ndarray, usable: tuple[float, float], settle_s: float) -> tuple[float, float]:
    a, b = float(w[0]), float(w[1])
    if not (math.isfinite(a) and math.isfinite(b)) or b <= a:
        raise InputError(f"{name} window must be A:B with A < B, got {a}:{b}")
    if a < t[0] - 1e-9 or b > t[-1] + 1e-9:
        raise InputError(f"{name} window {a:g}:{b:g} s lies outside the record ({t[0]:g} to {t[-1]:g} s)")
    if a < usable[0] - 1e-9 or b > usable[1] + 1e-9:
        raise InputError(f"{name} window {a:g}:{b:g} s reaches into the first or last {settle_s:.3g} s of a record "
                         f"that starts or ends with the drum turning, where the filters have not settled; "
                         f"keep it within {usable[0]:g}:{usable[1]:g} s")
    if np.count_nonzero((t >= a - 1e-9) & (t <= b + 1e-9)) < 3:
        raise InputError(f"{name} window {a:g}:{b:g} s holds fewer than 3 samples")
    return a, b


def estimate(record: Record, transient: tuple[float, float] | None = None,
             steady: tuple[float, float] | None = None, chain: signals.DisplacementChain | None = None,
             freq_chain: signals.FrequencyChain | None = None, speed_axis: str = "x") -> Estimate:
    """Displacement, spin speed and the Table-2 measures of an accelerometer record.

    Windows are in the record's time (s). Without steady, the steady window is the longest span
    where the estimated speed stays within 3 % of its maximum (:func:`steady_window`); without
    transient, the transient window runs from the record's start to the steady window's start.
    An end of the record that cuts a turning drum leaves chain.settle_s of unreliable displacement
    (NaN in x_m, z_m; windows must stay out of it).
    speed_axis: the acceleration the spin speed is read from, 'x' (ax, default) or 'z' (az); ax is
    cleaner for the paper's designs, whose x mode lies lower than the z mode (docs/measurement.md, "The chain").
    """
    chain = chain or signals.DisplacementChain()
    freq_chain = freq_chain or signals.FrequencyChain()
    if speed_axis not in ("x", "z"):
        raise InputError(f"speed axis must be 'x' or 'z', got {speed_axis!r}")
    _check_rate(record, chain)
    if record.checks is None:
        record = check_record(record)
    fs, t = record.fs_hz, record.t
    try:
        x = signals.acceleration_to_displacement(record.acc[:, 0], fs, chain)
        z = signals.acceleration_to_displacement(record.acc[:, 2], fs, chain)
        f = signals.instantaneous_frequency(record.acc[:, 0 if speed_axis == "x" else 2], fs, freq_chain)
    except ValueError as e:
        raise InputError(str(e)) from None
    if not f.valid.any():
        raise InputError("no valid spin-speed estimate in the record: the signal is too weak or below "
                         f"{freq_chain.min_hz:g} Hz throughout (is the drum turning?)")
    f_max = float(np.nanmax(f.freq_hz))
    if f_max > NYQUIST_MARGIN * fs / 2:
        raise InputError(f"sample rate {fs:g} Hz is too low for the spin frequency: the estimate reaches "
                         f"{f_max:.3g} Hz, above {100 * NYQUIST_MARGIN:g} % of the Nyquist frequency {fs / 2:g} Hz "
                         f"(higher speeds alias)")
    rpm = f.freq_hz * 60.0
    acc_filtered = signals.filter_acceleration(record.acc, fs, chain, axis=0)
    usable = _usable_span(t, acc_filtered, fs, chain.settle_s)
    inside = (t >= usable[0] - 1e-9) & (t <= usable[1] + 1e-9)
    if np.count_nonzero(inside) < chain.min_samples(fs) // 2:
        raise InputError(f"record is too short: with its strong ends only {usable[1] - usable[0]:.3g} s of "
                         f"displacement are reliable (the filters need {chain.settle_s:.3g} s at each end that "
                         f"cuts a turning drum); record from rest to rest, or longer")
    x, z = np.where(inside, x, np.nan), np.where(inside, z, np.nan)
    steady_auto = steady is None
    st = steady_window(t, np.where(inside, rpm, np.nan)) if steady_auto else _window("steady", steady, t, usable,
                                                                                      chain.settle_s)
    in_st = (t >= st[0] - 1e-9) & (t <= st[1] + 1e-9)
    if not np.isfinite(rpm[in_st]).any():
        raise InputError(f"steady window {st[0]:g}:{st[1]:g} s holds no valid spin-speed estimate (the drum below "
                         f"{freq_chain.min_hz:g} Hz, or too weak a signal): a steady amplitude needs a turning drum")
    rpm_steady = float(np.nanmean(rpm[in_st]))
    _check_steady_length(st, int(np.count_nonzero(in_st)), rpm_steady, steady_auto)
    gain = float(chain.gain(rpm_steady / 60.0, fs)[0])
    if gain < MIN_CHAIN_GAIN:
        raise InputError(_attenuation_message(chain, rpm_steady / 60.0, fs, gain))
    if transient is None:
        tr = (usable[0], st[0])
        if np.count_nonzero((t >= tr[0]) & (t < tr[1])) < 3:
            raise InputError("no transient before the steady window; give --transient A:B")
    else:
        tr = _window("transient", transient, t, usable, chain.settle_s)
    metrics = signals.table2_measures(t, x, z, tr, st)
    idx = np.flatnonzero(f.valid)
    spin = {"rpm_max": float(np.nanmax(rpm)), "rpm_steady": rpm_steady,
            "valid_from_s": float(t[idx[0]]), "valid_to_s": float(t[idx[-1]]),
            "valid_fraction": float(f.valid.mean())}
    return Estimate(record=record, t=t, x_m=x, z_m=z, rpm=rpm, valid=f.valid, acc_filtered=acc_filtered,
                    displacement_s=usable, transient_s=tr, steady_s=st,
                    steady_auto=steady_auto, metrics=metrics, spin=spin, chain_gain=gain, chain=chain,
                    freq_chain=freq_chain, speed_axis=speed_axis)


# ---------------------------------------------------------------------------------------------
# Validation: the twin driven like the measured machine
# ---------------------------------------------------------------------------------------------

def _edge_slope(t: np.ndarray, rpm: np.ndarray) -> float:
    """Least-squares slope (rpm/s) of a short stretch of the estimate."""
    if t.size < 2:
        return 0.0
    return float(np.polyfit(t - t[0], rpm, 1)[0])


def profile_from_estimate(est: Estimate, step_s: float = PROFILE_STEP_S, fill_s: float = 0.5) -> SpinProfile:
    """A table spin profile (time from the record's start) through the valid estimated rpm(t).

    Gaps inside the valid range are bridged linearly. Before the first valid sample (the drum
    below 1.5 Hz, or too weak a signal) the speed is filled by a ramp from rest: the slope of the
    first fill_s of valid estimate is extended back to 0 rpm, and 0 rpm before that; if that ramp
    would start before the record, a straight line from 0 rpm at the record's start is used. After
    the last valid sample the same is done forward when the drum is slowing (coast to rest along the
    last slope, then 0); a drum still speeding up or holding keeps its last speed. Points every step_s.
    """
    t = est.t - est.t[0]
    ok = est.valid
    tv, wv = t[ok], est.rpm[ok]
    end = float(t[-1])
    n_fill = max(2, int(round(fill_s * est.record.fs_hz)))
    times, rpms = [], []
    s0 = _edge_slope(tv[:n_fill], wv[:n_fill])
    t_rest = tv[0] - wv[0] / s0 if s0 > 0 else 0.0
    if t_rest > 0:
        times += [0.0, t_rest]
        rpms += [0.0, 0.0]
    else:
        times.append(0.0)
        rpms.append(0.0)
    grid = np.arange(tv[0], tv[-1], step_s)
    times += list(grid) + [float(tv[-1])]
    rpms += list(np.interp(grid, tv, wv)) + [float(wv[-1])]
    s1 = _edge_slope(tv[-n_fill:], wv[-n_fill:])
    t_stop = tv[-1] - wv[-1] / s1 if s1 < 0 else end
    if t_stop < end:
        times += [t_stop, end]
        rpms += [0.0, 0.0]
    elif end > tv[-1]:  # still coasting at the record's end (slope extended), or holding speed
        times.append(end)
        rpms.append(float(wv[-1] + s1 * (end - tv[-1])) if s1 < 0 else float(wv[-1]))
    times, rpms = np.asarray(times), np.asarray(rpms)
    keep = np.concatenate(([True], np.diff(times) > 1e-9))
    return SpinProfile(kind="table", rpm=float(np.max(rpms)), duration_s=end, times_s=tuple(times[keep]),
                       rpms=tuple(np.maximum(rpms[keep], 0.0)), source=f"estimated from {est.record.source}")


@dataclasses.dataclass(frozen=True)
class Validation:
    """The twin beside the measurement, like with like: rows of (key, twin, measurement,
    |twin - measurement|, twin_true), where twin is the twin's simulated accelerometer put through
    the same chain and windows as the record (twin_estimate) and twin_true its exact measures
    (twin_metrics, for reference: what the chain cannot see, such as the x mode, shows as the
    difference between the two twin columns)."""

    estimate: Estimate
    profile: SpinProfile
    trajectory: Trajectory
    twin_metrics: Metrics
    twin_estimate: Estimate | None  # None when the twin diverged
    rows: tuple[tuple[str, float, float, float, float], ...]
    twin_rpm_steady: float

    @property
    def ok(self) -> bool:
        return self.trajectory.ok

    def as_dict(self) -> dict:
        te = self.twin_estimate
        return {
            "measurement": self.estimate.as_dict(),
            "profile": {**self.profile.as_dict(), "t_s": list(self.profile.times_s), "rpm": list(self.profile.rpms)},
            "design": self.trajectory.design.as_dict(),
            "machine": self.trajectory.machine.as_dict(),
            "status": self.trajectory.status,
            "message": self.trajectory.message,
            "simulation_step_s": float(self.trajectory.t[1] - self.trajectory.t[0]),
            "twin_metrics": self.twin_metrics.as_dict(),
            "twin_through_chain": None if te is None else {"metrics": te.metrics, "spin": te.spin,
                                                           "gain_at_steady_speed": te.chain_gain},
            "table": [{"measure": k, "twin": a, "measurement": b, "abs_error": e, "twin_true": c}
                      for k, a, b, e, c in self.rows],
        }


def validate(record: Record, twin: TwinModel, design: Design | None = None, machine: Machine | None = None,
             options: SimOptions | None = None, **estimate_kwargs) -> Validation:
    """Estimate the record, simulate the twin driven by the estimated spin profile, put the twin's
    accelerometer through the same chain and windows, and compare the Table-2 measures (twin time =
    record time - record start).

    estimate_kwargs go to :func:`estimate` (windows, chains, speed axis).
    """
    return validate_estimate(estimate(record, **estimate_kwargs), twin, design, machine, options)


def twin_through_chain(est: Estimate, traj: Trajectory) -> Estimate:
    """The twin's run measured like the record: its accelerometer (Trajectory.acc, no gravity and no
    noise: the chain's high-pass removes the one, and the other is the record's) at the record's
    sample instants, through est's chain, frequency chain, speed axis and windows. The twin is to
    be simulated at a step dividing the record's (see validate_estimate), so the instants are
    simulation samples; a cubic spline takes them (exactly, at shared instants) and bridges a
    record whose stamps are slightly uneven. Raises InputError where the twin cannot be measured so.
    """
    rec = est.record
    t = rec.t - rec.t[0]
    dt = float(traj.t[1] - traj.t[0])
    if traj.t[-1] < t[-1] - dt / 2:
        raise InputError(f"the twin cannot be put through the chain like the record: its run ends at "
                         f"{traj.t[-1]:.6g} s, before the record's {t[-1]:.6g} s")
    acc = interpolate.CubicSpline(traj.t, traj.acc, axis=0)(np.minimum(t, traj.t[-1]))
    twin_rec = Record(t=rec.t, acc=acc, fs_hz=rec.fs_hz, source="twin (simulated accelerometer)",
                      checks={"note": "simulated, not checked"})
    try:
        return estimate(twin_rec, transient=est.transient_s, steady=est.steady_s, chain=est.chain,
                        freq_chain=est.freq_chain, speed_axis=est.speed_axis)
    except InputError as e:
        raise InputError(f"the twin cannot be put through the chain like the record: {e}") from None


def validate_estimate(est: Estimate, twin: TwinModel, design: Design | None = None,
                      machine: Machine | None = None, options: SimOptions | None = None) -> Validation:
    """:func:`validate` for a record already estimated. The twin is simulated at 1/(n fs), the
    largest such step no longer than options.timestep_s (and 5 ms), as synthesize does."""
    from twin.simulation import SimOptions, simulate

    profile = profile_from_estimate(est)
    options = record_step(twin, options or SimOptions(), est.record.fs_hz)[0]
    traj = simulate(twin, design or twin.design, machine or twin.machine, profile, options)[0]
    t0 = float(est.t[0])
    windows = Windows(transient=tuple(w - t0 for w in est.transient_s),
                      steady=tuple(min(w - t0, profile.duration_s) for w in est.steady_s))
    tm = compute_metrics(traj, windows)
    in_st = (traj.t >= windows.steady[0] - 1e-9) & (traj.t <= windows.steady[1] + 1e-9)
    nan = float("nan")
    twin_rpm = float(np.mean(traj.spin[in_st]) / RPM) if traj.ok else nan
    te = twin_through_chain(est, traj) if traj.ok else None
    chain_m = te.metrics if te is not None else dict.fromkeys(signals.TABLE2_KEYS, nan)
    rows = [(k, float(chain_m[k]), float(est.metrics[k]), abs(float(chain_m[k]) - float(est.metrics[k])),
             float(getattr(tm, k))) for k in signals.TABLE2_KEYS]
    rpm_chain = te.spin["rpm_steady"] if te is not None else nan
    rows.append(("rpm_steady", rpm_chain, est.spin["rpm_steady"], abs(rpm_chain - est.spin["rpm_steady"]), twin_rpm))
    return Validation(estimate=est, profile=profile, trajectory=traj, twin_metrics=tm, twin_estimate=te,
                      rows=tuple(rows), twin_rpm_steady=twin_rpm)
