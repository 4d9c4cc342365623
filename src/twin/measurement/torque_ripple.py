"""The drive record's plateau and ramp, and the least-squares fits of its torque: the once-per-turn
ripple the unbalance's weight makes, and the torque the load's inertia takes on the ramp.

The drum's equation about its axis, with gravity g, the drive's torque T, the drum's speed w and
angle psi, the unbalance m_u at radius r at angle psi + phi, and the spin inertia J of the drum and
its load:

    T = J w' + m_u g r cos(psi + phi) + m_u r a_t + friction

a_t is the tub's acceleration along the unbalance's direction of travel: the unbalance's
centrifugal force shakes the suspension, and its motion, seen by the unbalance, comes back as a
torque (at twice the drum frequency, and at once where it is not the same in x and z). At a
constant speed the first term vanishes and the ripple at the drum frequency is m_u g r: the
unbalance in kg m is its amplitude over g. On a ramp the torque the inertia takes, J w', adds.
The fits here take each record as it is; twin.measurement.unbalance corrects what the suspension's
part leaves in them, with the twin.

A drive's speed loop does not hold the speed exactly constant: the unbalance's weight ripples it
(a stiff velocity servo by +-0.5 rpm under 2 kg at 90 rpm; a soft PI loop, a machine's speed_kp_Nms
and speed_ki_Nm, by several rpm), and the drum's inertia then takes J w' of the torque at the drum
frequency: the motor's torque ripple is not the unbalance's weight alone. fit_ripple therefore fits
the drum's mean acceleration over each reading's period with the same terms and takes J times it out
of the torque's (the load's torque, T - J w'), with J the record's own inertia from its ramp.

A torque reading is taken as the mean over the sample period before it (what twin.sim.drive gives,
and what a drive that averages its current reads): the fits read it against the drum's angle at the
middle of that period, and integrate it period by period. Pure numpy functions of arrays; the
windows are boolean masks over the record's samples.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import signal as sp_signal

PLATEAU_SLOPE_RPM_S = 5.0  # a plateau: the smoothed speed changes by less than 5 rpm/s
SLOPE_WINDOW_S = 1.0  # ... its slope a Savitzky-Golay derivative over 1 s (a turn at 60 rpm: the
# unbalance's weight ripples the speed of a stiff servo's drum by +-0.5 rpm at 2 kg, 4 rpm/s at 90 rpm)
MIN_RPM = 10.0  # below this the drum is not turning (a plateau is above it)
SETTLE_S = 1.0  # the fit starts 1 s into the plateau: the tub's transient from the approach has decayed
MIN_PLATEAU_S = 2.0  # the fit window: at least 2 s ...
MIN_TURNS = 3.0  # ... and 3 drum turns
MIN_RAMP_RPM = 10.0  # a ramp raises the speed by at least 10 rpm ...
MIN_RAMP_S = 0.3  # ... over at least 0.3 s
BLOCK_S = 0.05  # the inertia fit's blocks: torque integrated over 50 ms against the speed's change
LINE_THRESHOLD = 5.0  # a line in the torque is real when its amplitude exceeds 5 of its noise's RMS


@dataclasses.dataclass(frozen=True)
class Window:
    """A span of the record: its sample mask and its times (s)."""

    mask: np.ndarray
    start_s: float
    end_s: float

    @property
    def samples(self) -> int:
        return int(np.count_nonzero(self.mask))

    @property
    def span(self) -> tuple[float, float]:
        return (self.start_s, self.end_s)


def _odd_window(fs: float, seconds: float, least: int = 5) -> int:
    n = max(least, int(round(seconds * fs)))
    return n + 1 - n % 2


def speed_slope(speed_rpm: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """(the smoothed speed (rpm), its slope (rpm/s)): Savitzky-Golay of order 2 over SLOPE_WINDOW_S."""
    n = min(_odd_window(fs, SLOPE_WINDOW_S), speed_rpm.size - (1 - speed_rpm.size % 2))
    if n < 3:
        return speed_rpm.astype(float), np.zeros(speed_rpm.size)
    smooth = sp_signal.savgol_filter(speed_rpm, n, 2)
    slope = sp_signal.savgol_filter(speed_rpm, n, 2, deriv=1, delta=1.0 / fs)
    return smooth, slope


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) of each run of True in mask."""
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


@dataclasses.dataclass(frozen=True)
class Spans:
    """Where the record holds its plateau and its ramp (None: no ramp after the plateau), and the
    longest constant-speed span it found (for a refusal's message)."""

    plateau: Window | None
    ramp: Window | None
    plateau_rpm: float
    longest_s: float
    longest_turns: float
    run: tuple[int, int] | None

    @property
    def turns(self) -> float:
        """The plateau's fit window in drum turns."""
        return 0.0 if self.plateau is None else (self.plateau.end_s - self.plateau.start_s) * self.plateau_rpm / 60.0


def find_spans(t: np.ndarray, speed_rpm: np.ndarray, fs: float) -> Spans:
    """The plateau (the longest span of constant speed above MIN_RPM, less its first SETTLE_S) and the
    ramp after it (the rising span that follows, to where the speed levels off or falls again).
    plateau is None when the longest constant span is shorter than MIN_PLATEAU_S (one of fewer than
    MIN_TURNS turns is returned: Spans.turns says so, the caller refuses it)."""
    smooth, slope = speed_slope(np.asarray(speed_rpm, float), fs)
    flat = (np.abs(slope) <= PLATEAU_SLOPE_RPM_S) & (smooth >= MIN_RPM)
    runs = _runs(flat)
    if not runs:
        return Spans(None, None, float("nan"), 0.0, 0.0, None)
    a, b = max(runs, key=lambda r: (t[r[1] - 1] - t[r[0]], -r[0]))
    start = float(t[a]) + SETTLE_S
    end = float(t[b - 1])
    mask = (t >= start - 1e-9) & (t <= end + 1e-9)
    rpm = float(np.mean(speed_rpm[mask])) if mask.any() else float(np.mean(speed_rpm[a:b]))
    whole_s, whole_turns = float(t[b - 1] - t[a]), float(t[b - 1] - t[a]) * rpm / 60.0
    if end - start < MIN_PLATEAU_S - 1e-9 or np.count_nonzero(mask) < 10:
        return Spans(None, None, rpm, whole_s, whole_turns, (a, b))
    plateau = Window(mask, start, end)
    ramp = None
    rising = [r for r in _runs(slope > PLATEAU_SLOPE_RPM_S) if r[0] >= b - 1]
    if rising:
        c, d = rising[0]
        after = [r for r in runs if r[0] == d]
        stop = after[0][1] if after else d
        rise = float(np.max(smooth[c:stop]) - rpm)
        if rise >= MIN_RAMP_RPM and t[stop - 1] - t[c] >= MIN_RAMP_S:
            ramp = Window((t >= t[c] - 1e-9) & (t <= t[stop - 1] + 1e-9), float(t[c]), float(t[stop - 1]))
    return Spans(plateau, ramp, rpm, whole_s, whole_turns, (a, b))


def drum_angle(t: np.ndarray, speed_rpm: np.ndarray) -> np.ndarray:
    """The drum's angle (rad) from the record's start: its speed integrated (trapezoid)."""
    w = np.asarray(speed_rpm, float) * (2 * math.pi / 60.0)
    return np.concatenate(([0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))))


def reading_angle(psi: np.ndarray) -> np.ndarray:
    """The drum's angle at the middle of each reading's period (the period before it; the first
    reading's own)."""
    psi = np.asarray(psi, float)
    return np.concatenate((psi[:1], 0.5 * (psi[1:] + psi[:-1])))


def noise_variance(res: np.ndarray, parameters: int) -> float:
    """The variance of least-squares residuals per degree of freedom, widened for positively
    correlated ones (lag-1 correlation rho: by (1 + rho) / (1 - rho), an AR(1) noise's)."""
    res = np.asarray(res, float)
    dof = max(1, res.size - parameters)
    ss = float(res @ res)
    rho = float(res[1:] @ res[:-1] / ss) if res.size > 2 and ss > 0 else 0.0
    widen = (1 + rho) / (1 - rho) if 0 < rho < 0.99 else (100.0 if rho >= 0.99 else 1.0)
    return ss / dof * widen


def _ols(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(coefficients, (X^T X)^-1, residuals) of y ~ X."""
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    return coef, np.linalg.pinv(X.T @ X), y - X @ coef


@dataclasses.dataclass(frozen=True)
class RippleFit:
    """The torque on a plateau as  c0 + c1 (t - t_mid) + A cos(psi + phi) + second-harmonic terms.

    The torque is the load's, T - J w' (the module): amplitude_Nm: A, with sigma_Nm its standard
    deviation (least squares, widened for correlated residuals); phase_rad: phi, the angle of the
    unbalance at psi = 0; dc_Nm: c0 (friction and the power the suspension takes); second_Nm: the
    twice-per-turn amplitude; residual_Nm: the RMS left; residual: what is left at each sample, and
    gain: the 2 x 2 block of (X^T X)^-1 along A's direction (sigma_of gives the standard deviation for
    another residual). inertia_kg_m2: the J taken out (0: none); speed_ripple_rpm: the speed's
    once-per-turn amplitude; inertia_Nm: the once-per-turn amplitude of the J w' taken out. coef: the
    torque's own terms as read (curve), load_coef: the load's.
    """

    amplitude_Nm: float
    sigma_Nm: float
    phase_rad: float
    dc_Nm: float
    second_Nm: float
    residual_Nm: float
    samples: int
    residual: np.ndarray = dataclasses.field(repr=False, default=None)
    gain: float = dataclasses.field(repr=False, default=0.0)
    coef: np.ndarray = dataclasses.field(repr=False, default=None)
    t_mid: float = 0.0
    inertia_kg_m2: float = 0.0
    speed_ripple_rpm: float = 0.0
    inertia_Nm: float = 0.0
    load_coef: np.ndarray = dataclasses.field(repr=False, default=None)

    def sigma_of(self, residual: np.ndarray) -> float:
        """A's standard deviation were the residual this (e.g. what the twin does not explain)."""
        return math.sqrt(max(0.0, self.gain * noise_variance(residual, 6)))

    @property
    def sigma_white_Nm(self) -> float:
        """A's standard deviation for the white part of the residual alone (its variance from the
        sample-to-sample differences, which the suspension's slow motion left in the residual hardly has)."""
        d = np.diff(self.residual)
        return math.sqrt(max(0.0, self.gain * float(d @ d) / (2 * max(1, d.size))))

    def curve(self, t: np.ndarray, psi: np.ndarray, once_only: bool = False) -> np.ndarray:
        """The fitted torque at times t (the record's, from its start) and drum angles psi; once_only:
        the load's mean and once-per-turn term alone (what the unbalance's weight makes)."""
        X = np.column_stack([np.ones(np.size(t)), np.asarray(t) - self.t_mid, _ripple_terms(reading_angle(psi))])
        c = (self.load_coef if once_only and self.load_coef is not None else self.coef).copy()
        if once_only:
            c[[1, 4, 5]] = 0.0
        return X @ c


def _ripple_terms(psi: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(psi), np.sin(psi), np.cos(2 * psi), np.sin(2 * psi)], axis=1)


def mean_acceleration(t: np.ndarray, speed_rpm: np.ndarray) -> np.ndarray:
    """The drum's mean acceleration (rad/s^2) over each reading's period (the period before it, as a
    torque reading's: the change of the speed over it; the first reading's 0)."""
    w = np.asarray(speed_rpm, float) * (2 * math.pi / 60.0)
    return np.concatenate(([0.0], np.diff(w) / np.diff(t)))


def fit_ripple(t: np.ndarray, torque: np.ndarray, psi: np.ndarray, window: Window, speed_rpm: np.ndarray | None = None,
               inertia_kg_m2: float = 0.0) -> RippleFit:
    """The plateau's torque ripple: least squares over the window (see RippleFit); with the record's
    speed and the drum's inertia, the load's (T - J w', the speed fitted with the same terms)."""
    m = window.mask
    tt = t[m] - 0.5 * (window.start_s + window.end_s)
    X = np.column_stack([np.ones(tt.size), tt, _ripple_terms(reading_angle(psi)[m])])
    coef, inv, res = _ols(X, np.asarray(torque, float)[m])
    load, speed_ripple, inertia_Nm = coef, 0.0, 0.0
    if speed_rpm is not None and inertia_kg_m2 > 0:
        # the acceleration over each reading's period fitted with the same terms: J times it is the share
        # of the torque the drum's inertia took (its readings' differences: the speed sensor's noise is
        # differenced, nearly nothing of it at the drum frequency)
        both = np.column_stack([mean_acceleration(t, speed_rpm)[m], np.asarray(speed_rpm, float)[m]])
        dw, speed = np.linalg.lstsq(X, both, rcond=None)[0].T  # one factorisation for both fits
        load = coef - inertia_kg_m2 * dw
        speed_ripple = math.hypot(speed[2], speed[3])
        inertia_Nm = inertia_kg_m2 * math.hypot(dw[2], dw[3])
    else:
        inertia_kg_m2 = 0.0
    a, b = load[2], load[3]
    amp = math.hypot(a, b)
    u = np.array([a, b]) / amp if amp > 0 else np.array([1.0, 0.0])
    gain = float(u @ inv[2:4, 2:4] @ u)
    return RippleFit(amplitude_Nm=amp, sigma_Nm=math.sqrt(max(0.0, gain * noise_variance(res, X.shape[1]))),
                     phase_rad=math.atan2(-b, a), dc_Nm=float(load[0]), second_Nm=math.hypot(load[4], load[5]),
                     residual_Nm=float(np.sqrt(np.mean(res * res))), samples=int(tt.size), residual=res, gain=gain,
                     coef=coef, t_mid=0.5 * (window.start_s + window.end_s), inertia_kg_m2=float(inertia_kg_m2),
                     speed_ripple_rpm=speed_ripple, inertia_Nm=inertia_Nm, load_coef=load)


@dataclasses.dataclass(frozen=True)
class InertiaFit:
    """The torque the drum's inertia takes: J (kg m^2) with its standard deviation, from blocks of the
    torque integrated against the speed's change (so no derivative of the speed is taken)."""

    inertia_kg_m2: float
    sigma_kg_m2: float
    blocks: int
    residual: np.ndarray = dataclasses.field(repr=False, default=None)
    gain: float = dataclasses.field(repr=False, default=0.0)

    def sigma_of(self, residual: np.ndarray) -> float:
        """J's standard deviation were the residual this."""
        return math.sqrt(max(0.0, self.gain * noise_variance(residual, 6)))

    @property
    def sigma_white_kg_m2(self) -> float:
        """J's standard deviation for the white part of the block residuals alone (RippleFit's)."""
        d = np.diff(self.residual)
        return math.sqrt(max(0.0, self.gain * float(d @ d) / (2 * max(1, d.size))))


def fit_inertia(t: np.ndarray, speed_rpm: np.ndarray, torque: np.ndarray, psi: np.ndarray, window: Window,
                fs: float) -> InertiaFit:
    """Over the window (the plateau and the ramp after it), in blocks of BLOCK_S: the torque's integral
    over each block (its readings times their periods) ~ J (the block's change of speed) + c0 (its
    length) + the ripple's terms' integrals (trapezoid)."""
    idx = np.flatnonzero(window.mask)
    per = max(2, int(round(BLOCK_S * fs)))
    nb = (idx.size - 1) // per
    if nb < 8:
        return InertiaFit(float("nan"), float("nan"), nb)
    k0 = idx[0] + per * np.arange(nb)
    k1 = k0 + per
    w = np.asarray(speed_rpm, float) * (2 * math.pi / 60.0)
    f = np.column_stack([np.ones(t.size), _ripple_terms(psi)])
    seg = np.column_stack([np.asarray(torque, float)[1:], 0.5 * (f[1:] + f[:-1])]) * np.diff(t)[:, None]
    cum = np.vstack([np.zeros((1, seg.shape[1])), np.cumsum(seg, axis=0)])
    integral = cum[k1] - cum[k0]
    X = np.column_stack([w[k1] - w[k0], integral[:, 1:]])
    coef, inv, res = _ols(X, integral[:, 0])
    gain = float(inv[0, 0])
    return InertiaFit(float(coef[0]), math.sqrt(max(0.0, gain * noise_variance(res, X.shape[1]))), nb, res, gain)


@dataclasses.dataclass(frozen=True)
class Line:
    """The strongest line of a signal in a band, apart from the drum's harmonics: its frequency (Hz),
    amplitude, and the amplitude noise alone would reach (LINE_THRESHOLD of its RMS)."""

    freq_hz: float
    amplitude: float
    drum_amplitude: float
    threshold: float


def strongest_line(t: np.ndarray, x: np.ndarray, window: Window, drum_hz: float, f_lo: float, f_hi: float) -> Line:
    """The strongest sinusoid of x over the window at frequencies in [f_lo, f_hi] Hz (a four-times
    zero-padded FFT: a grid of a quarter of the resolution 1 / window length), leaving out those within
    one resolution of the drum's first three harmonics; and the amplitude at the drum frequency itself."""
    m = window.mask
    tt, y = t[m], np.asarray(x, float)[m]
    y = y - np.polyval(np.polyfit(tt - tt.mean(), y, 1), tt - tt.mean())
    n = y.size
    fs = (n - 1) / float(tt[-1] - tt[0])
    res = fs / n
    drum = float(2 * abs(np.exp(-2j * math.pi * drum_hz * (tt - tt[0])) @ y) / n)
    spectrum = 2 * np.abs(np.fft.rfft(y, 4 * n)) / n
    freqs = np.fft.rfftfreq(4 * n, 1.0 / fs)
    keep = (freqs >= f_lo) & (freqs <= f_hi)
    keep &= np.all(np.abs(freqs[:, None] - drum_hz * np.arange(1, 4)[None, :]) > res, axis=1)
    if not keep.any():
        return Line(float("nan"), 0.0, drum, math.inf)
    amps, freqs = spectrum[keep], freqs[keep]
    k = int(np.argmax(amps))
    noise = float(np.sqrt(np.median(amps ** 2) / math.log(2)))  # a Rayleigh amplitude's RMS from its median
    return Line(float(freqs[k]), float(amps[k]), drum, LINE_THRESHOLD * noise)
