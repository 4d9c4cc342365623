"""Accelerometer signal processing of the paper's measurement chain
(docs/paper.md#the-measurement-chain).

Pure functions of arrays with an explicit sample rate ``fs`` (Hz), in the style of scipy.signal:

* :func:`acceleration_to_displacement` -- low-pass, high-pass, zero-phase, trapezoidal
  integration twice, a high-pass after each integration;
* :func:`instantaneous_frequency` -- high-pass, Hilbert analytic signal, unwrapped phase, time
  derivative, Savitzky-Golay smoothing, with unreliable samples marked invalid;
* :func:`table2_measures` -- the Table-2 measures of a displacement record, with the key names and
  definitions of ``twin simulate``'s metrics;
* :func:`find_spikes` and :func:`flat_tops` -- the damage a record can carry (single-sample glitches,
  a saturated sensor), found before the chain turns it into a plausible wrong number.

Zero-phase filtering and its amplitude correction
-------------------------------------------------
Filtering forward and then backward (``scipy.signal.sosfiltfilt``) cancels the phase, but the
signal passes the filter twice, so the magnitude response is squared: a Butterworth designed for
cut-off fc is -3 dB at fc after one pass and -6 dB after two. The correction (Winter's dual-pass
correction, as in biomechanics practice) designs the single-pass Butterworth at a shifted cut-off
so that the *double-pass* magnitude at the nominal fc equals what the single-pass design had
there, 1/sqrt(2). An order-n Butterworth has |H|^2 = 1 / (1 + (W/Wc)^(2n)) in the pre-warped
frequency W = tan(pi f / fs) of the bilinear transform; |H(fc)|^4 = 1/2 gives

    Wc' = W(fc) / C  (low-pass),   Wc' = W(fc) * C  (high-pass),   C = (sqrt(2) - 1)^(1 / (2 n)),

and fc' = fs / pi * arctan(Wc'). For n = 5, C = 0.9157 (20 Hz -> 21.8 Hz at 300 Hz sampling). The
double-pass response is then exactly -3 dB at fc, flatter than a single pass in the pass band and
steeper in the stop band; :func:`zero_phase_gain` gives it at any frequency.

References
----------
Boyraz P., Gunduz M., Mechatronics 23 (2013) 581-593, section 3.
Winter D.A., Biomechanics and Motor Control of Human Movement, 4th ed., Wiley 2009, section 3.4.4.
Savitzky A., Golay M.J.E., Analytical Chemistry 36 (1964) 1627-1639.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
from scipy import integrate, ndimage, signal

from twin.core.metrics import TABLE2_KEYS, Windows, extremes, table2, window_masks  # noqa: F401 (TABLE2_KEYS: read from here)

BTYPES = ("lowpass", "highpass")


def _check_cutoff(cutoff_hz: float, fs: float, order: int, what: str = "cutoff_hz") -> None:
    if not (fs > 0 and math.isfinite(fs)):
        raise ValueError(f"fs must be a positive finite number, got {fs!r}")
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1:
        raise ValueError(f"order must be an integer >= 1, got {order!r}")
    if not (0 < cutoff_hz < fs / 2):
        raise ValueError(f"{what} must lie in (0, fs/2) = (0, {fs / 2:g}) Hz, got {cutoff_hz!r}")


def double_pass_cutoff(cutoff_hz: float, fs: float, order: int, btype: str = "lowpass") -> float:
    """Single-pass Butterworth cut-off (Hz) whose forward-backward response is -3 dB at cutoff_hz.

    Parameters
    ----------
    cutoff_hz : float
        Wanted -3 dB frequency of the zero-phase (double-pass) filter, 0 < cutoff_hz < fs/2.
    fs : float
        Sample rate in Hz.
    order : int
        Order of the single-pass Butterworth.
    btype : {'lowpass', 'highpass'}

    Returns
    -------
    float
        The cut-off to design the single pass with (above cutoff_hz for a low-pass, below for a
        high-pass). See the module docstring for the derivation.
    """
    _check_cutoff(cutoff_hz, fs, order)
    if btype not in BTYPES:
        raise ValueError(f"btype must be 'lowpass' or 'highpass', got {btype!r}")
    c = (math.sqrt(2.0) - 1.0) ** (1.0 / (2 * order))
    w = math.tan(math.pi * cutoff_hz / fs)
    w = w / c if btype == "lowpass" else w * c
    f = fs / math.pi * math.atan(w)
    if not f < fs / 2 * 0.999:
        raise ValueError(f"cutoff_hz {cutoff_hz:g} Hz is too close to fs/2 = {fs / 2:g} Hz for a "
                         f"corrected zero-phase {btype} of order {order}")
    return f


def zero_phase_sos(cutoff_hz: float, fs: float, order: int = 5, btype: str = "lowpass") -> np.ndarray:
    """Second-order sections of the Butterworth to run through sosfiltfilt, corrected so the
    double pass is -3 dB at cutoff_hz (:func:`double_pass_cutoff`)."""
    f = double_pass_cutoff(cutoff_hz, fs, order, btype)
    return signal.butter(order, f, btype=btype, fs=fs, output="sos")


def zero_phase_gain(freq_hz, cutoff_hz: float, fs: float, order: int = 5, btype: str = "lowpass") -> np.ndarray:
    """Magnitude of the corrected forward-backward filter at freq_hz (the single-pass gain squared)."""
    sos = zero_phase_sos(cutoff_hz, fs, order, btype)
    _, h = signal.sosfreqz(sos, worN=np.atleast_1d(np.asarray(freq_hz, float)), fs=fs)
    return np.abs(h) ** 2


def zero_phase_filter(x, fs: float, cutoff_hz: float, order: int = 5, btype: str = "lowpass",
                      axis: int = -1) -> np.ndarray:
    """Butterworth filter applied forward and backward (zero phase), double-pass corrected.

    The edges are padded by even reflection over three periods of the cut-off (at most the record
    length less one sample; sosfiltfilt's default is a few samples of odd reflection). Odd
    reflection about the end value turns an oscillation cut off at value s into a step of 2 s in
    the padding, which a high-pass followed by integration turns into a large slow error; even
    reflection keeps the mean. A record that ends (or starts) with a strong signal is still
    unreliable near that end, see :attr:`DisplacementChain.settle_s`.

    Parameters
    ----------
    x : array_like
        Signal, sampled at fs along axis.
    fs : float
        Sample rate in Hz.
    cutoff_hz : float
        -3 dB frequency of the zero-phase response.
    order : int
        Order of each pass (the paper uses 5).
    btype : {'lowpass', 'highpass'}
    axis : int

    Returns
    -------
    ndarray
        The filtered signal, same shape as x.
    """
    x = np.asarray(x, dtype=np.float64)
    sos = zero_phase_sos(cutoff_hz, fs, order, btype)
    n = x.shape[axis]
    padlen = min(n - 1, int(math.ceil(3.0 * fs / cutoff_hz)))
    return signal.sosfiltfilt(sos, x, axis=axis, padtype="even", padlen=padlen)


def integrate_trapezoid(x, fs: float, axis: int = -1) -> np.ndarray:
    """Running integral by the trapezoidal rule, starting at 0 (same length as x).

    Its frequency response is (w T / 2) / tan(w T / 2) times the exact 1 / (j w): 0.992 at 15 Hz
    with fs = 300 Hz (:func:`trapezoid_gain`).
    """
    if not (fs > 0 and math.isfinite(fs)):
        raise ValueError(f"fs must be a positive finite number, got {fs!r}")
    return integrate.cumulative_trapezoid(np.asarray(x, dtype=np.float64), dx=1.0 / fs, axis=axis, initial=0)


def trapezoid_gain(freq_hz, fs: float) -> np.ndarray:
    """Magnitude of the trapezoidal integrator relative to exact integration at freq_hz."""
    a = np.pi * np.asarray(freq_hz, float) / fs
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(a == 0, 1.0, a / np.tan(a))


@dataclasses.dataclass(frozen=True)
class DisplacementChain:
    """Settings of the acceleration -> displacement chain; defaults are the paper's."""

    lowpass_hz: float = 20.0  # against the noise of oversampling
    lowpass_order: int = 5
    highpass_hz: float = 1.5  # the capacitive sensor's DC term, and the DC each integration brings
    highpass_order: int = 5

    @property
    def settle_s(self) -> float:
        """How far from an end that cuts a strong signal the displacement is unreliable: 4.5
        periods of the high-pass cut-off (3 s at 1.5 Hz), beyond which a sine of 4-15 Hz cut off at
        the record's end is within 0.5 % of its amplitude (3.8 % at 2 s). A record that starts and
        ends at rest has no such cut."""
        return 4.5 / self.highpass_hz

    def min_samples(self, fs: float) -> int:
        """Shortest record the chain can treat: five periods of the high-pass cut-off."""
        return int(math.ceil(5.0 * fs / self.highpass_hz))

    def gain(self, freq_hz, fs: float) -> np.ndarray:
        """Gain of the whole chain at freq_hz relative to an exact double integral (1 = no error)."""
        return (zero_phase_gain(freq_hz, self.lowpass_hz, fs, self.lowpass_order, "lowpass")
                * zero_phase_gain(freq_hz, self.highpass_hz, fs, self.highpass_order, "highpass") ** 3
                * trapezoid_gain(freq_hz, fs) ** 2)


def _check_chain(chain: DisplacementChain, fs: float, n: int) -> None:
    _check_cutoff(chain.lowpass_hz, fs, chain.lowpass_order, "lowpass_hz")
    _check_cutoff(chain.highpass_hz, fs, chain.highpass_order, "highpass_hz")
    if chain.highpass_hz >= chain.lowpass_hz:
        raise ValueError(f"highpass_hz ({chain.highpass_hz:g}) must be below lowpass_hz ({chain.lowpass_hz:g})")
    if n < chain.min_samples(fs):
        raise ValueError(f"record has {n} samples; the {chain.highpass_hz:g} Hz high-pass needs "
                         f"at least {chain.min_samples(fs)} ({chain.min_samples(fs) / fs:.2f} s)")


def filter_acceleration(acc, fs: float, chain: DisplacementChain | None = None, axis: int = -1) -> np.ndarray:
    """The chain's first stage: zero-phase low-pass then high-pass (gravity and bias removed)."""
    chain = chain or DisplacementChain()
    acc = np.asarray(acc, dtype=np.float64)
    _check_chain(chain, fs, acc.shape[axis])
    a = zero_phase_filter(acc, fs, chain.lowpass_hz, chain.lowpass_order, "lowpass", axis)
    return zero_phase_filter(a, fs, chain.highpass_hz, chain.highpass_order, "highpass", axis)


def acceleration_to_displacement(acc, fs: float, chain: DisplacementChain | None = None,
                                 axis: int = -1) -> np.ndarray:
    """Displacement (m) from acceleration (m/s^2) by the paper's chain.

    low-pass -> high-pass (both zero-phase, double-pass corrected) -> trapezoidal integration ->
    high-pass -> trapezoidal integration -> high-pass. The result has no content below about the
    high-pass cut-off, so a slow motion (the start of a run-up) is not recovered; at a steady spin
    frequency f the amplitude is scaled by ``chain.gain(f, fs)`` (0.961 at 15 Hz, fs = 300 Hz).

    Parameters
    ----------
    acc : array_like
        Acceleration in m/s^2 sampled at fs along axis (gravity and any constant bias are removed
        by the first high-pass).
    fs : float
        Sample rate in Hz.
    chain : DisplacementChain, optional
        Cut-offs and orders (default: the paper's 20 Hz / 1.5 Hz, 5th order).
    axis : int

    Returns
    -------
    ndarray
        Displacement in m, same shape as acc.
    """
    chain = chain or DisplacementChain()

    def hp(y):
        return zero_phase_filter(y, fs, chain.highpass_hz, chain.highpass_order, "highpass", axis)

    a = filter_acceleration(acc, fs, chain, axis)
    v = hp(integrate_trapezoid(a, fs, axis))
    return hp(integrate_trapezoid(v, fs, axis))


@dataclasses.dataclass(frozen=True)
class FrequencyChain:
    """Settings of the instantaneous-frequency chain.

    highpass_hz: the "very low" cut-off that removes gravity, bias and drift before the Hilbert
    transform; lowpass_hz (None: none) limits noise; smooth_s and polyorder: the Savitzky-Golay
    window (s) and polynomial order; min_hz: below it an estimate is invalid (the paper's 1.5 Hz:
    those components were filtered out); min_amplitude: an envelope below this fraction of the
    record's 99th-percentile envelope is invalid (noise, or a drum at rest); edge_s: seconds at
    either end of the record that are invalid (at least half a smoothing window), for the Hilbert
    transform's edge effect: a tone cut off abruptly at the record's end reads within 0.05 % at
    15 Hz and 2 % at 3 Hz beyond 0.5 s of the cut (a record that starts and ends at rest has no
    cut, and its low-speed ends are invalid anyway).
    """

    highpass_hz: float = 0.5
    highpass_order: int = 2
    lowpass_hz: float | None = None
    lowpass_order: int = 5
    smooth_s: float = 0.5
    polyorder: int = 2
    min_hz: float = 1.5
    min_amplitude: float = 0.01
    edge_s: float = 0.5

    def window(self, fs: float) -> int:
        """Savitzky-Golay window length in samples (odd, > polyorder)."""
        n = int(round(self.smooth_s * fs)) | 1
        return max(n, self.polyorder + 2 | 1)


@dataclasses.dataclass(frozen=True)
class InstantaneousFrequency:
    """freq_hz: smoothed instantaneous frequency, NaN where invalid; valid: bool mask;
    envelope: magnitude of the analytic signal (units of the input)."""

    freq_hz: np.ndarray
    valid: np.ndarray
    envelope: np.ndarray


def instantaneous_frequency(x, fs: float, chain: FrequencyChain | None = None) -> InstantaneousFrequency:
    """Instantaneous frequency of a 1-D signal by the paper's chain.

    high-pass (zero-phase) -> [optional low-pass] -> Hilbert analytic signal -> phase -> unwrap ->
    time derivative / (2 pi) -> Savitzky-Golay smoothing. A sample is invalid when the smoothed
    frequency is below chain.min_hz or not below fs/2, when the envelope is below
    chain.min_amplitude of its 99th percentile (at any sample of the smoothing window), and within
    chain.edge_s of either end (the Hilbert transform's edge effect).

    Parameters
    ----------
    x : array_like, 1-D
        Signal sampled at fs (an acceleration, for the spin speed).
    fs : float
        Sample rate in Hz.
    chain : FrequencyChain, optional

    Returns
    -------
    InstantaneousFrequency
    """
    chain = chain or FrequencyChain()
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1:
        raise ValueError(f"x must be 1-D, got shape {x.shape}")
    _check_cutoff(chain.highpass_hz, fs, chain.highpass_order, "highpass_hz")
    win = chain.window(fs)
    if x.size < max(win, int(math.ceil(3 * fs / chain.highpass_hz))):
        raise ValueError(f"signal has {x.size} samples; the frequency chain needs at least "
                         f"{max(win, int(math.ceil(3 * fs / chain.highpass_hz)))}")
    y = zero_phase_filter(x, fs, chain.highpass_hz, chain.highpass_order, "highpass")
    if chain.lowpass_hz is not None:
        y = zero_phase_filter(y, fs, chain.lowpass_hz, chain.lowpass_order, "lowpass")
    z = signal.hilbert(y)
    envelope = np.abs(z)
    phase = np.unwrap(np.angle(z))
    raw = np.gradient(phase) * fs / (2.0 * np.pi)
    freq = signal.savgol_filter(raw, win, chain.polyorder, mode="interp")
    ref = np.percentile(envelope, 99)
    strong = envelope >= chain.min_amplitude * ref if ref > 0 else np.zeros(x.size, bool)
    # A weak sample spoils every smoothed value whose window covers it.
    strong = np.convolve((~strong).astype(float), np.ones(win), mode="same") < 0.5
    valid = strong & (freq >= chain.min_hz) & (freq < fs / 2)
    edge = max(win // 2, int(math.ceil(chain.edge_s * fs)))
    valid[:edge] = False
    valid[x.size - edge:] = False
    return InstantaneousFrequency(freq_hz=np.where(valid, freq, np.nan), valid=valid, envelope=envelope)


def table2_measures(t, x_m, z_m, transient: tuple[float, float], steady: tuple[float, float]) -> dict[str, float]:
    """The paper's Table 2 (docs/paper.md) from a displacement record, as ``twin.core.metrics.compute_metrics`` defines them.

    Transient window [a, b), steady window [a, b] (s); x_m, z_m in metres; the result in mm under
    the metric names x_tr_max_mm, x_tr_min_mm, z_tr_max_mm, z_tr_min_mm (signed extremes) and
    x_ss_amp_mm, z_ss_amp_mm ((max - min) / 2 over the steady window), each extreme refined by the
    same parabola through its three samples.
    """
    t = np.asarray(t, float)
    tr, st = window_masks(t, Windows(tuple(transient), tuple(steady)))
    if tr.sum() < 3 or st.sum() < 3:
        raise ValueError("transient and steady windows must each hold at least 3 samples")
    return table2(extremes(t, np.asarray(x_m, float), np.asarray(z_m, float), tr, st))


# ---------------------------------------------------------------------------------------------
# Damage: single-sample spikes and flat tops
# ---------------------------------------------------------------------------------------------

def neighbour_prediction(t, x) -> tuple[np.ndarray, np.ndarray]:
    """Each sample predicted from its four nearest neighbours (i-2, i-1, i+1, i+2; the four nearest
    others at the two first and last samples) by the cubic through them, at the actual times t.

    Returns (prediction, gain): x - prediction is the sample's departure from its neighbours, and
    gain = sqrt(1 + sum of the weights squared) is how much white noise that residual carries
    relative to the noise on one sample (sqrt(1 + 2 (4/6)^2 + 2 (1/6)^2) = 1.394 on a uniform grid).
    On a uniform grid the weights are (-1, 4, 4, -1) / 6: a sine of 20 samples per period leaves
    0.16 % of its amplitude (at its crest), a sine of 12 samples per period 1.2 %.
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    n = t.size
    if n < 5:
        raise ValueError(f"need at least 5 samples to compare each with its neighbours, got {n}")
    k = np.arange(n)[:, None] + np.array([-2, -1, 1, 2])[None, :]
    k[0], k[1], k[-2], k[-1] = [1, 2, 3, 4], [0, 2, 3, 4], [n - 1, n - 3, n - 4, n - 5], [n - 2, n - 3, n - 4, n - 5]
    tk = t[k]
    w = np.ones((n, 4))
    for j in range(4):
        for m in range(4):
            if m != j:
                w[:, j] *= (t - tk[:, m]) / (tk[:, j] - tk[:, m])
    xk = x[k] if x.ndim == 1 else x[k].transpose(0, 2, 1)  # (n, 4) or (n, axes, 4)
    pred = np.einsum("nj,nj->n", w, xk) if x.ndim == 1 else np.einsum("nj,naj->na", w, xk)
    return pred, np.sqrt(1.0 + np.sum(w ** 2, axis=1))


def noise_scale(t, x) -> float:
    """A robust RMS of the noise on x's samples: 1.4826 times the median |departure| from the
    neighbours' cubic over its noise gain (:func:`neighbour_prediction`). A smooth signal's own
    departure counts in it (0.16 % of a sine's amplitude at 20 samples per period)."""
    pred, gain = neighbour_prediction(t, x)
    return float(1.4826 * np.median(np.abs(np.asarray(x, float) - pred) / gain))


SPIKE_SHAPE = np.array([1, -4, 6, -4, 1]) / 6.0  # the departure a unit spike leaves at i-2 .. i+2
STEP_SHAPE = np.array([1, -3, 3, -1]) / 6.0  # ... a unit step between i-1 and i, at i-2 .. i+1
SPIKE_OVER_STEP = 2.0  # a spike must fit the departures at least twice as well as a step


@dataclasses.dataclass(frozen=True)
class Spikes:
    """Samples far from their neighbours on one signal, sorted by the shape of the departure.

    index: isolated spikes (one bad sample: the departures around it are a spike's, SPIKE_SHAPE,
    alone or beside steps); value, predicted: the sample and what it would be without the spike
    (its neighbours' cubic prediction, or its value less the fitted spike when steps sit beside it);
    ratio: its departure over the detection threshold (> 1); departure: the largest |departure|
    around it (that of the spike alone, or of the stretch it sits in with steps beside it); beside:
    the largest step fitted beside it (0: none); spans: (first, last) flagged index around it.
    steps: the first sample after each
    sudden change of level on its own (STEP_SHAPE, a force that changes at once, such as a motor
    switched off or a friction damper reversing: real, not damage), step_heights their sizes (least
    squares, > 0); bursts: (first, last) index of each flagged stretch that is none of these
    (several bad samples in a row, and the like), burst_peaks their largest |departure|; pulses:
    the first flagged index of each spike or burst that :meth:`taller_than` let pass.
    """

    index: np.ndarray
    value: np.ndarray
    predicted: np.ndarray
    ratio: np.ndarray
    steps: tuple[int, ...]
    bursts: tuple[tuple[int, int], ...]
    step_heights: tuple[float, ...]
    burst_peaks: tuple[float, ...]
    departure: tuple[float, ...]
    beside: tuple[float, ...]
    spans: tuple[tuple[int, int], ...]
    pulses: tuple[int, ...] = ()

    def taller_than(self, height: float) -> Spikes:
        """Only what departs by more than height: spikes (a spike with a step taller than height
        beside it is a burst: mending the spike would leave the steps) and bursts; the rest, pulses."""
        dep = np.asarray(self.departure, float)
        low = dep <= height
        wide = ~low & (np.asarray(self.beside, float) > height)
        tall = np.flatnonzero(~low & ~wide)
        bursts = sorted([*zip(self.bursts, self.burst_peaks), *((self.spans[i], dep[i]) for i in np.flatnonzero(wide))])
        keep = [(span, float(peak)) for span, peak in bursts if peak > height]
        pulses = [int(i) for i in self.index[low]] + [span[0] for span, peak in bursts if peak <= height]
        return dataclasses.replace(self, index=self.index[tall], value=self.value[tall],
                                   predicted=self.predicted[tall], ratio=self.ratio[tall],
                                   departure=tuple(dep[tall]), beside=tuple(self.beside[i] for i in tall),
                                   spans=tuple(self.spans[i] for i in tall),
                                   bursts=tuple(span for span, _ in keep), burst_peaks=tuple(peak for _, peak in keep),
                                   pulses=tuple(sorted(self.pulses + tuple(pulses))))


def spike_ratio(t, x, k: float, window_s: float, floor: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each sample's departure from its neighbours' cubic prediction (:func:`neighbour_prediction`,
    divided by its noise gain) over the detection threshold: k times the local robust noise scale,
    1.4826 times the median |departure| over window_s (at least 25 samples) around the sample, a
    moving MAD that a few spikes do not move; or k times floor where that is larger (a noiseless or
    coarsely quantised stretch has a local scale of 0). A smooth signal's own departure (0.16 % of
    the amplitude at 20 samples per period) is part of the local scale, so a strong steady spin
    does not trigger it. The two first and last samples, with neighbours on one side only, are not
    judged (ratio 0). Returns (ratio, threshold, prediction); a ratio above 1 flags the sample.
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    pred, gain = neighbour_prediction(t, x)
    fs = (t.size - 1) / float(t[-1] - t[0])
    w = max(25, int(round(window_s * fs)) | 1)
    a = np.abs(x - pred) / gain
    # One-sided at the two first and last samples: a cubic extrapolation is too poor to judge by.
    a[:2], a[-2:] = np.median(a[2:2 + w]), np.median(a[-2 - w:-2])
    thr = k * np.maximum(1.4826 * ndimage.median_filter(a, size=w, mode="reflect"), floor) * gain
    ratio = a * gain / thr
    ratio[:2] = ratio[-2:] = 0.0
    return ratio, thr, pred


def _fit_shapes(d: np.ndarray, thr: np.ndarray, lo: int, hi: int, parts) -> tuple[float, bool, np.ndarray]:
    """Least squares of the departures d[lo:hi] on shapes placed at their start indices, parts
    [(shape, start), ...]: (sum of squares left, whether nothing left exceeds thr, the sizes)."""
    a = np.zeros((hi - lo, len(parts)))
    for j, (shape, start) in enumerate(parts):
        i0, i1 = max(start, lo), min(start + shape.size, hi)
        a[i0 - lo:i1 - lo, j] = shape[i0 - start:i1 - start]
    size = np.linalg.lstsq(a, d[lo:hi], rcond=None)[0]
    left = d[lo:hi] - a @ size
    return float(left @ left), bool(np.all(np.abs(left) <= thr[lo:hi])), size


def find_spikes(t, x, k: float, window_s: float, floor: float) -> Spikes:
    """The samples :func:`spike_ratio` flags, sorted into isolated spikes, steps and bursts.

    Each stretch of flagged samples (no more than 4 apart) is fitted, by least squares on the
    departures within 5 samples of its largest, with a single spike there or a step on either side
    of it, and named by the fit that leaves nothing above the threshold: a spike only when it also
    leaves less than 1/SPIKE_OVER_STEP of what the best step leaves (on a uniform grid a spike
    departs as SPIKE_SHAPE and a step as STEP_SHAPE, which correlate at 0.93: near the threshold,
    noise can make a step look like a spike, and a doubtful one is kept as a step). When neither
    does, the spike with one step, then two, anywhere in the window (a glitch between a friction
    damper's reversals, which fall a few samples apart on a fast spin) is tried: a spike with the
    largest step beside it and the stretch's largest departure. A stretch that none explains is a
    burst.
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    ratio, thr, pred = spike_ratio(t, x, k, window_s, floor)
    d = x - pred
    flagged = np.flatnonzero(ratio > 1.0)
    iso, iso_pred, departure, beside, spans, steps, heights, bursts, peaks = [], [], [], [], [], [], [], [], []
    groups = np.split(flagged, np.flatnonzero(np.diff(flagged) > 4) + 1) if flagged.size else []
    for g in groups:
        c = int(g[np.argmax(ratio[g])])
        lo, hi = max(2, c - 5), min(x.size - 2, c + 6)
        spike = _fit_shapes(d, thr, lo, hi, [(SPIKE_SHAPE, c - 2)])
        step, start = min(((_fit_shapes(d, thr, lo, hi, [(STEP_SHAPE, s)]), s) for s in (c - 1, c - 2)),
                          key=lambda f: f[0][0])
        if spike[1] and (not step[1] or SPIKE_OVER_STEP * spike[0] < step[0]):
            iso.append(c)
            iso_pred.append(pred[c])
            departure.append(abs(float(d[c])))
            beside.append(0.0)
        elif step[1]:
            steps.append(start + 2)
            heights.append(abs(float(step[2][0])))
            continue
        else:
            both = _spike_beside_steps(d, thr, lo, hi, c)
            if both is None:
                bursts.append((int(g[0]), int(g[-1])))
                peaks.append(float(np.max(np.abs(d[g[0]:g[-1] + 1]))))
                continue
            iso.append(c)
            iso_pred.append(x[c] - float(both[0]))
            departure.append(float(np.max(np.abs(d[g[0]:g[-1] + 1]))))
            beside.append(float(np.max(np.abs(both[1:]))))
        spans.append((int(g[0]), int(g[-1])))
    iso = np.asarray(iso, int)
    return Spikes(iso, x[iso], np.asarray(iso_pred, float), ratio[iso], tuple(steps), tuple(bursts), tuple(heights),
                  tuple(peaks), tuple(departure), tuple(beside), tuple(spans))


def _spike_beside_steps(d: np.ndarray, thr: np.ndarray, lo: int, hi: int, c: int) -> np.ndarray | None:
    """Sizes (spike, step, ...) of the fewest steps (one, else two) in d[lo:hi] that with a spike at
    c leave nothing above thr (the best such fit), or None. Steps on both sides of c itself are
    left out together: with the spike they are degenerate (SPIKE_SHAPE is their difference)."""
    starts = range(c - 6, c + 4)
    for n in (1, 2):
        fits = [_fit_shapes(d, thr, lo, hi, [(SPIKE_SHAPE, c - 2)] + [(STEP_SHAPE, s) for s in combo])
                for combo in itertools.combinations(starts, n) if not {c - 2, c - 1} <= set(combo)]
        good = [f for f in fits if f[1]]
        if good:
            return min(good, key=lambda f: f[0])[2]
    return None


def flat_tops(x, level: float, tol: float, quantum: float, slack: float = 0.0) -> np.ndarray:
    """Samples of x in flat tops at level: runs of n >= 2 consecutive samples within tol of level
    whose entry and exit steps are both steeper than a smooth crest flattened by the quantisation
    could be. A crest y = top - c k^2 / 2 (k in samples) rounds n samples to one level only when
    c (n - 1)^2 / 8 <= quantum, and is then entered by a step c n / 2 <= 4 n quantum / (n - 1)^2;
    a step above that plus one quantum (the rounding) and slack (what the noise can add) is a wave
    cut off by a saturated sensor (8 quanta for n = 2, 3 for n = 3, 1.25 for n = 5). So clipping
    that removes less than about two quanta from a crest is not told from a flat crest, and need
    not be. A run at the record's first or last sample counts as entered there. Returns their indices.
    """
    x = np.asarray(x, float)
    at = np.abs(x - level) <= tol
    edges = np.diff(np.concatenate(([0], at.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)  # [start, end)
    keep = []
    for a, b in zip(starts, ends):
        n = b - a
        if n < 2:
            continue
        smooth = quantum * (1.0 + 4.0 * n / (n - 1) ** 2) + slack
        steep_in = a == 0 or abs(x[a - 1] - level) > smooth
        steep_out = b == x.size or abs(x[b] - level) > smooth
        if steep_in and steep_out:
            keep.append(np.arange(a, b))
    return np.concatenate(keep) if keep else np.zeros(0, int)
