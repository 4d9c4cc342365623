"""Estimation: the paper's measurement chain (twin.measurement.signals) applied to a record gives
the Table-2 measures and the spin speed."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from twin.core.errors import InputError
from twin.measurement import signals
from twin.measurement.damage import check_record
from twin.measurement.record import Record


NYQUIST_MARGIN = 0.8  # a spin estimate above 0.8 fs/2 is too close to Nyquist to trust (aliasing)
STEADY_TOLERANCE = 0.03  # the automatic steady window: speed within 3 % of its maximum
MIN_STEADY_S = 0.5  # a steady window: at least 0.5 s (the speed estimate's smoothing window) ...
MIN_STEADY_PERIODS = 5  # ... and 5 spin periods (_check_steady_length)
MIN_STEADY_SAMPLES = 20  # ... and 20 samples (0.5 s at 40 Hz, the slowest rate the 20 Hz low-pass allows)
MIN_CHAIN_GAIN = 0.95  # the chain may read a steady amplitude at most 5 % low (the accuracy target)
EDGE_PROBE_S = 0.5  # the stretch at each end whose signal decides whether that end cuts a turning drum
STRONG_EDGE = 0.1  # ... when its RMS exceeds this fraction of the record's largest (see _usable_span)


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
                         f"fs must exceed {2 * chain.lowpass_hz:g} Hz; lower `lowpass_hz` or record faster)") from None
    try:
        signals.double_pass_cutoff(chain.highpass_hz, fs, chain.highpass_order, "highpass")
    except ValueError as e:
        raise InputError(f"high-pass: {e}") from None
    if not chain.highpass_hz < chain.lowpass_hz:
        raise InputError(f"`highpass_hz` ({chain.highpass_hz:g} Hz) must be below `lowpass_hz` ({chain.lowpass_hz:g} Hz)")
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
                         f"give `steady=(A, B)`")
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
                return (f"{head}: the spin is too close to the {chain.lowpass_hz:g} Hz low-pass; raise `lowpass_hz` to "
                        f"at least {lp} Hz")
        return (f"{head}: no low-pass below the Nyquist frequency {fs / 2:g} Hz passes it, and the trapezoidal "
                f"integration loses {100 * (1 - signals.trapezoid_gain(f_hz, fs) ** 2):.1f} % at this sample rate; "
                f"record faster")
    hp = math.floor(10 * chain.highpass_hz) / 10
    while hp > 0.1 and dataclasses.replace(chain, highpass_hz=hp).gain(f_hz, fs)[0] < MIN_CHAIN_GAIN:
        hp = round(hp - 0.1, 1)
    return (f"{head}: the spin is too close to the {chain.highpass_hz:g} Hz high-pass; lower `highpass_hz` to at most "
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
            raise InputError("no transient before the steady window; give `transient=(A, B)`")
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
