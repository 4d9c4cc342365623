"""The measurement chain's signal steps on signals with known answers (twin.measurement.signals)."""

import math

import numpy as np
import pytest
from scipy import signal as sps

from twin import SpinProfile, Windows, compute_metrics, simulate
from twin.measurement.signals import (TABLE2_KEYS, DisplacementChain, FrequencyChain, acceleration_to_displacement,
                          double_pass_cutoff, instantaneous_frequency, integrate_trapezoid, table2_measures,
                          trapezoid_gain, zero_phase_filter, zero_phase_gain)

FS = 300.0


def amplitude_phase(t, y, f):
    """Least-squares amplitude and phase (rad) of y ~ A sin(2 pi f t + phi)."""
    w = 2 * np.pi * f
    a, b = np.linalg.lstsq(np.column_stack([np.sin(w * t), np.cos(w * t)]), y, rcond=None)[0]
    return math.hypot(a, b), math.atan2(b, a)


# -- zero-phase filtering ------------------------------------------------------------------------

@pytest.mark.parametrize("btype, fc", [("lowpass", 20.0), ("highpass", 1.5)])
@pytest.mark.parametrize("order", [2, 5])
def test_double_pass_is_minus_3db_at_the_cutoff(btype, fc, order):
    # The corrected design: forward-backward magnitude 1/sqrt(2) at fc, the single-pass value.
    assert zero_phase_gain(fc, fc, FS, order, btype)[0] == pytest.approx(1 / math.sqrt(2), rel=1e-9)
    # Without the correction the double pass would be -6 dB there (scipy's plain design squared).
    sos = sps.butter(order, fc, btype=btype, fs=FS, output="sos")
    assert abs(sps.sosfreqz(sos, worN=[fc], fs=FS)[1][0]) ** 2 == pytest.approx(0.5, rel=1e-9)
    moved = double_pass_cutoff(fc, FS, order, btype)
    assert (moved > fc) if btype == "lowpass" else (moved < fc)


def test_filtered_sine_at_the_cutoff_keeps_phase_and_is_minus_3db():
    t = np.arange(0, 30, 1 / FS)
    for btype, f in (("lowpass", 20.0), ("highpass", 1.5)):
        y = zero_phase_filter(np.sin(2 * np.pi * f * t), FS, f, 5, btype)
        mid = slice(t.size // 4, 3 * t.size // 4)  # away from the padded ends
        amp, phi = amplitude_phase(t[mid], y[mid], f)
        # 0.2 % / 0.002 rad: the residual of a finite record (edge transients leak a little);
        # an uncorrected double pass would be 0.5 (-29 %), a single pass would shift phase by ~2 rad.
        assert amp == pytest.approx(1 / math.sqrt(2), rel=2e-3), btype
        assert abs(phi) < 2e-3, btype


def test_pass_band_is_flat_and_gravity_is_removed():
    t = np.arange(0, 20, 1 / FS)
    x = np.sin(2 * np.pi * 8 * t) + 9.81 + 0.3
    y = zero_phase_filter(zero_phase_filter(x, FS, 20.0, 5, "lowpass"), FS, 1.5, 5, "highpass")
    mid = slice(600, -600)
    # 8 Hz lies in both pass bands: the corrected responses there are 1 within 1e-4 (closed form).
    assert np.max(np.abs(y[mid] - np.sin(2 * np.pi * 8 * t[mid]))) < 2e-3


# -- integration ---------------------------------------------------------------------------------

def test_trapezoid_of_a_cosine_has_the_closed_form_gain():
    # The trapezoidal recursion maps cos(w t) to tan-warped sin(w t) / w exactly (plus a constant).
    f = 15.0
    t = np.arange(0, 2, 1 / FS)
    w = 2 * np.pi * f
    y = integrate_trapezoid(np.cos(w * t), FS)
    expect = trapezoid_gain(f, FS) * np.sin(w * t) / w
    assert np.max(np.abs(y - expect)) < 1e-12
    assert trapezoid_gain(f, FS) == pytest.approx(0.991762, abs=1e-6)  # (pi/20) / tan(pi/20)


@pytest.mark.parametrize("f", [5.0, 10.0, 15.0])
def test_sine_acceleration_integrates_to_the_right_amplitude_and_phase(f):
    # a = -A w^2 sin(w t + p) is the acceleration of x = A sin(w t + p), here with gravity and bias.
    t = np.arange(0, 20, 1 / FS)
    w, amp, p = 2 * np.pi * f, 4.5e-3, 0.7
    acc = -amp * w**2 * np.sin(w * t + p) + 9.81 + 0.4
    chain = DisplacementChain()
    x = acceleration_to_displacement(acc, FS, chain)
    mid = slice(int(4 * FS), int(16 * FS))
    got_amp, got_phase = amplitude_phase(t[mid], x[mid], f)
    # The chain's gain is known in closed form (0.9646 at 15 Hz: 2.3 % low-pass, 1.6 % trapezoid);
    # 0.1 % is the finite-record residual. Phase: zero-phase filters, trapezoid has no phase error
    # for a centred sine, so within 1 mrad.
    assert got_amp == pytest.approx(amp * chain.gain(f, FS)[0], rel=1e-3)
    assert got_amp == pytest.approx(amp, rel=0.05)
    assert abs(got_phase - p) < 1e-3
    assert np.max(np.abs(x[mid])) < 1.05 * amp  # no drift left by the integrations


@pytest.mark.parametrize("f, phase", [(4.0, 0.0), (15.0, 0.0), (15.0, 0.7)])
def test_a_record_cut_mid_oscillation_settles_within_settle_s(f, phase):
    # A record that starts and ends with the sine at full swing (a drum still turning): the
    # filters' edge transients die out within chain.settle_s of each end.
    t = np.arange(0, 16, 1 / FS)
    w, amp = 2 * np.pi * f, 4.5e-3
    chain = DisplacementChain()
    x = acceleration_to_displacement(-amp * w**2 * np.sin(w * t + phase) + 9.81, FS, chain)
    err = np.abs(x - chain.gain(f, FS)[0] * amp * np.sin(w * t + phase)) / amp
    far = np.minimum(t, t[-1] - t) >= chain.settle_s
    # 1 % of the amplitude (a fifth of the steady-amplitude target); measured 0.5 % at 15 Hz.
    assert chain.settle_s == 3.0 and err[far].max() < 0.01
    assert err[~far].max() > 0.02  # and the excluded ends do need excluding


def test_chain_refuses_what_it_cannot_do():
    with pytest.raises(ValueError, match="lowpass_hz must lie in"):
        acceleration_to_displacement(np.zeros(3000), 30.0)
    with pytest.raises(ValueError, match="needs at least 1000"):
        acceleration_to_displacement(np.zeros(500), FS)
    with pytest.raises(ValueError, match="must be below lowpass_hz"):
        acceleration_to_displacement(np.zeros(3000), FS, DisplacementChain(lowpass_hz=1.0, highpass_hz=1.5))
    with pytest.raises(ValueError, match="order must be an integer"):
        zero_phase_filter(np.zeros(100), FS, 5.0, order=0)


# -- instantaneous frequency ---------------------------------------------------------------------

def test_chirp_frequency_is_recovered():
    # A linear sweep 1 -> 16 Hz that starts and ends quietly (Tukey taper), like a drum run-up
    # from rest and back.
    t = np.arange(0, 20, 1 / FS)
    f0, f1 = 1.0, 16.0
    x = sps.windows.tukey(t.size, 0.2) * sps.chirp(t, f0=f0, t1=t[-1], f1=f1, method="linear")
    truth = f0 + (f1 - f0) * t / t[-1]
    est = instantaneous_frequency(x, FS)
    ok = est.valid
    assert not ok[truth < 1.4].any()  # below the 1.5 Hz threshold (less the estimate's own error)
    assert ok[(truth > 1.6) & (t < t[-1] - 0.5)].all()  # everything else but the record's last 0.5 s
    rel = np.abs(est.freq_hz[ok] - truth[ok]) / truth[ok]
    # A quadratic Savitzky-Golay window follows a linear sweep exactly; what is left is the
    # Hilbert transform's bias where the taper changes the amplitude (0.7 % near 1.5 Hz, 0.2 % in
    # the last second) and nearly nothing in between. A wrong scale (2 pi, fs) or a smoother
    # lagging by a tenth of its window fails these bounds.
    assert np.max(rel) < 0.01
    assert np.max(rel[truth[ok] > 3.0]) < 3e-3
    assert np.median(rel) < 1e-4
    assert np.all(np.isnan(est.freq_hz[~ok]))


def test_frequencies_below_the_threshold_are_invalid():
    t = np.arange(0, 20, 1 / FS)
    f = np.where(t < 10, 1.0, 8.0)  # 1 Hz (below 1.5 Hz) then 8 Hz, amplitude 1 throughout
    x = np.sin(2 * np.pi * np.cumsum(f) / FS)
    est = instantaneous_frequency(x, FS)
    assert not est.valid[t < 9.75].any()  # up to half a smoothing window before the jump
    inside = (t > 11) & (t < 17)  # clear of the jump and of the abrupt end (0.2 % bias there)
    assert est.valid[inside].all()
    # The Hilbert kernel's slow 1/t tail carries the jump: 0.14 % a second after it, hence 0.2 %.
    assert np.nanmax(np.abs(est.freq_hz[inside] - 8.0)) < 2e-3 * 8


def test_weak_signal_is_invalid_not_reported():
    t = np.arange(0, 20, 1 / FS)
    x = np.sin(2 * np.pi * 10 * t) * (t > 5)  # at rest, then turning
    x = x + 1e-4 * np.random.default_rng(0).standard_normal(t.size)
    est = instantaneous_frequency(x, FS, FrequencyChain(min_amplitude=0.01))
    assert not est.valid[t < 4.9].any()
    inside = (t > 6.5) & (t < 17)  # clear of the abrupt start and of the record's end
    assert est.valid[inside].all()
    assert np.nanmax(np.abs(est.freq_hz[inside] - 10.0)) < 1e-3 * 10  # 0.1 %


# -- Table 2 -------------------------------------------------------------------------------------

def test_table2_measures_are_the_simulate_metrics(twin_model):
    profile = SpinProfile(duration_s=12.0)
    traj = simulate(twin_model, profile=profile)[0]
    windows = Windows(transient=(0.0, 5.0), steady=(10.0, 12.0))
    m = compute_metrics(traj, windows)
    got = table2_measures(traj.t, traj.x, traj.z, windows.transient, windows.steady)
    assert tuple(got) == TABLE2_KEYS
    for k in TABLE2_KEYS:
        assert got[k] == getattr(m, k), k  # same definition, bit for bit
