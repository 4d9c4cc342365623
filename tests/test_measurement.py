"""Sensor model, record reader, estimate and validate end to end against known truth (twin.measurement)."""

import csv
import itertools
import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest

from twin import SpinProfile, preset, simulate
from twin.cli import main
from twin.measurement.damage import inspect_samples
from twin.measurement.estimate import estimate, steady_window
from twin.measurement.reading import read_record
from twin.measurement.record import Record, STANDARD_G
from twin.measurement.sensor import SensorModel, sim_step, synthesize
from twin.measurement.validate import profile_from_estimate, twin_through_chain, validate
from twin.model.twin_model import GRAVITY
from twin.measurement.signals import TABLE2_KEYS, table2_measures

UPDOWN = SpinProfile(kind="updown", duration_s=20.0, down_at_s=12.0)  # the paper's run-up, hold, stop
MEMS = SensorModel(noise_m_s2=0.05, bits=12, bias_m_s2=(0.4, -0.3, 0.5), seed=3)
IDEAL = SensorModel(noise_m_s2=0.0, bits=0)


def write_record(path, t, acc, header=("t", "ax", "ay", "az")):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        cols = {"t": t, "ax": acc[:, 0], "ay": acc[:, 1], "az": acc[:, 2]}
        for i in range(len(t)):
            w.writerow([repr(float(cols[h][i])) for h in header])
    return path


@pytest.fixture(scope="module")
def mems(twin_model):
    return synthesize(twin_model, preset("paper"), profile=UPDOWN, sensor=MEMS)


@pytest.fixture(scope="module")
def record_csv(mems, tmp_path_factory):
    return write_record(tmp_path_factory.mktemp("rec") / "rec.csv", mems.record.t, mems.record.acc)


# -- the sensor model ----------------------------------------------------------------------------

def test_sensor_model_adds_gravity_bias_noise_then_clips_and_quantises():
    n = 200_000
    acc = np.zeros((n, 3))
    acc[:10, 0] = 500.0  # far beyond +-10 g
    s = SensorModel(bias_m_s2=(0.5, -0.2, 0.1), noise_m_s2=0.3, bits=12, seed=7)
    out, clipped = s.read(acc)
    assert clipped == 10 and np.all(out[:10, 0] == s.range_m_s2)
    rest = out[10:]
    # Means within 4 standard errors of the noise (0.3 / sqrt(n) = 7e-4 m/s^2) plus half an LSB.
    tol = 4 * 0.3 / math.sqrt(n) + s.lsb_m_s2 / 2
    assert np.allclose(rest.mean(axis=0), [0.5, -0.2, 0.1 + GRAVITY], atol=tol)
    # Noise RMS: quantisation adds lsb^2/12 in quadrature (lsb = 0.048 m/s^2 here); 2 % sampling slack.
    assert rest.std(axis=0) == pytest.approx(np.sqrt(0.3**2 + s.lsb_m_s2**2 / 12) * np.ones(3), rel=0.02)
    assert s.lsb_m_s2 == pytest.approx(2 * 10 * STANDARD_G / 4096)
    assert np.allclose(out / s.lsb_m_s2, np.round(out / s.lsb_m_s2), atol=1e-9)  # on the grid
    again, _ = SensorModel(bias_m_s2=(0.5, -0.2, 0.1), noise_m_s2=0.3, bits=12, seed=7).read(acc)
    assert np.array_equal(out, again)  # seeded
    other, _ = SensorModel(bias_m_s2=(0.5, -0.2, 0.1), noise_m_s2=0.3, bits=12, seed=8).read(acc)
    assert not np.array_equal(out, other)
    clean, _ = SensorModel(gravity=False, noise_m_s2=0.0, bits=0).read(acc[10:20])
    assert np.array_equal(clean, acc[10:20])


def test_simulation_step_puts_every_sample_on_the_simulation_grid():
    assert sim_step(300.0) == (pytest.approx(1 / 300), 1)
    assert sim_step(100.0) == (pytest.approx(0.005), 2)
    assert sim_step(150.0) == (pytest.approx(1 / 300), 2)
    assert sim_step(1000.0) == (pytest.approx(0.001), 1)


def test_synthetic_record_is_the_twin_accelerometer_sample_for_sample(twin_model):
    syn = synthesize(twin_model, profile=SpinProfile(duration_s=4.0), sensor=IDEAL)
    traj = syn.trajectory
    assert traj.t[1] == pytest.approx(1 / 300) and syn.record.fs_hz == 300.0
    expect = traj.acc.copy()
    expect[:, 2] += GRAVITY
    assert np.array_equal(syn.record.acc, expect)
    assert np.array_equal(syn.x_m, traj.x) and np.allclose(syn.record.t, traj.t, atol=1e-12)
    assert np.all(syn.record.acc[:, 1] == 0.0)  # ay: along the drum axis, no motion in the planar model


def test_synthesis_refuses_a_sample_rate_below_nyquist(twin_model):
    with pytest.raises(Exception, match="too low for the spin frequency"):
        synthesize(twin_model, profile=SpinProfile(duration_s=4.0), sensor=SensorModel(fs_hz=25.0))


# -- estimate against the truth ------------------------------------------------------------------

def accuracy(syn, est):
    t = syn.record.t
    truth = table2_measures(t, syn.x_m, syn.z_m, est.transient_s, est.steady_s)
    st = (t >= est.steady_s[0]) & (t <= est.steady_s[1])
    above = syn.rpm > 180.0  # 3 Hz
    rel = np.abs(est.rpm[above] - syn.rpm[above]) / syn.rpm[above]
    return truth, float(np.mean(syn.rpm[st])), rel


def test_estimate_meets_the_accuracy_targets_on_a_noisy_record(mems):
    est = estimate(mems.record)
    truth, rpm_true, rel = accuracy(mems, est)
    # The targets, on the paper's run-up/hold/stop with a 0.05 m/s^2, 12-bit sensor.
    for k in ("x_ss_amp_mm", "z_ss_amp_mm"):
        assert est.metrics[k] == pytest.approx(truth[k], rel=0.05), k
    assert est.spin["rpm_steady"] == pytest.approx(rpm_true, rel=0.02)
    assert np.isfinite(rel).mean() >= 0.98 and np.percentile(rel[np.isfinite(rel)], 95) <= 0.02
    # The automatic window is the hold at top speed: within 3 % of 900 rpm from 6.3 s to the stop at 12 s.
    assert est.steady_auto and abs(est.steady_s[0] - 6.3) < 0.5 and abs(est.steady_s[1] - 12.0) < 0.2
    assert est.transient_s == (0.0, est.steady_s[0])
    assert set(est.metrics) == set(TABLE2_KEYS)


def test_steady_amplitude_error_is_the_chains_known_gain(twin_model):
    # Without noise the only error left at steady state is the chain's deterministic gain
    # (2.3 % low-pass + 1.6 % trapezoid at 15 Hz): the estimate equals truth x gain within 0.5 %
    # (the rest is the peak interpolation of a 20-samples-per-cycle sine).
    syn = synthesize(twin_model, preset("paper-f3"), profile=UPDOWN, sensor=IDEAL)
    est = estimate(syn.record)
    truth, _, _ = accuracy(syn, est)
    assert est.chain_gain == pytest.approx(0.9646, abs=2e-4)
    for k in ("x_ss_amp_mm", "z_ss_amp_mm"):
        assert est.metrics[k] == pytest.approx(truth[k] * est.chain_gain, rel=5e-3), k


def test_a_record_that_ends_spinning_loses_its_unsettled_end(twin_model, tmp_path, capsys):
    # The paper's ramp without the stop: the record ends at 900 rpm, so its last settle_s (3 s)
    # of displacement is unreliable and the automatic steady window ends before it.
    syn = synthesize(twin_model, preset("paper"), profile=SpinProfile(duration_s=14.0), sensor=MEMS)
    est = estimate(syn.record)
    assert est.displacement_s == (0.0, pytest.approx(11.0))
    assert np.all(np.isnan(est.x_m[syn.record.t > 11.001])) and np.all(np.isfinite(est.x_m[syn.record.t < 11]))
    assert est.steady_s[1] == pytest.approx(11.0, abs=0.01)
    truth, rpm_true, _ = accuracy(syn, est)
    for k in ("x_ss_amp_mm", "z_ss_amp_mm"):
        assert est.metrics[k] == pytest.approx(truth[k], rel=0.05), k
    path = write_record(tmp_path / "ramp.csv", syn.record.t, syn.record.acc)
    assert main(["estimate", str(path), "--steady", "12:14"]) == 2
    assert "reaches into the first or last 3 s of a record" in capsys.readouterr().err


def test_steady_window_is_the_longest_span_near_the_maximum():
    t = np.round(np.arange(0, 12, 0.1), 10)
    # A hold at 1000 rpm (1-4 s), a dip to 900, a longer hold at 990 (5-10 s), then a stop.
    rpm = np.interp(t, [0, 1, 4, 4.5, 5, 10, 11], [0, 1000, 1000, 900, 990, 990, 0])
    assert steady_window(t, rpm) == (pytest.approx(4.9), pytest.approx(10.0))  # >= 970 rpm from 4.89 s
    rpm[75] = np.nan  # an invalid sample at 7.5 s splits the second hold: the first is now longest
    assert steady_window(t, rpm) == (pytest.approx(1.0), pytest.approx(4.1))
    assert steady_window(t, rpm, tolerance=0.0) == (pytest.approx(1.0), pytest.approx(4.0))


# -- validate ------------------------------------------------------------------------------------

def test_validate_drives_the_twin_like_the_record(twin_model, mems):
    v = validate(mems.record, twin_model, preset("paper"))
    assert v.ok
    p = v.profile
    assert p.kind == "table" and p.times_s[0] == 0.0 and p.rpms[0] == 0.0 and p.rpms[-1] == 0.0
    # Driven by the estimated speed, the twin's drum follows the record's: steady speed within 0.1 %.
    rows = {k: (a, b, e, c) for k, a, b, e, c in v.rows}
    assert rows["rpm_steady"][0] == pytest.approx(rows["rpm_steady"][1], rel=1e-3)
    assert rows["rpm_steady"][3] == pytest.approx(rows["rpm_steady"][1], rel=1e-3)  # the twin's true drum speed
    # Like with like: the twin's accelerometer through the same chain and windows. Same design and
    # machine as the record, so every measure agrees within the record's noise (measured: 1.6 % at
    # most, on z_ss), transients included; the twin's exact x transient is 2.6 mm off, because the
    # chain's 1.5 Hz high-passes remove the 1 Hz x mode (compared with it, the twin looked wrong).
    for k in TABLE2_KEYS:
        a, b, e, c = rows[k]
        assert e == pytest.approx(abs(a - b)) and e < 0.02 * abs(b), k
    assert abs(rows["x_tr_min_mm"][3] - rows["x_tr_min_mm"][1]) > 2.0
    # The twin's run follows the true one: its true steady amplitude is the record's truth within 1 %.
    truth, _, _ = accuracy(mems, v.estimate)
    assert rows["x_ss_amp_mm"][3] == pytest.approx(truth["x_ss_amp_mm"], rel=0.01)
    assert v.trajectory.t[1] == pytest.approx(1 / 300)  # simulated at a step dividing the record's


def test_profile_fill_ramps_from_rest_to_the_first_valid_estimate(mems):
    est = estimate(mems.record)
    p = profile_from_estimate(est)
    first = int(np.flatnonzero(est.valid)[0])
    t1 = est.t[first]
    # A straight ramp from 0 rpm at the record's start (the estimate's slope would reach 0 before it).
    assert p.omega(0.0) == 0.0
    assert p.omega(t1 / 2) * 60 / (2 * math.pi) == pytest.approx(est.rpm[first] / 2, rel=0.02)
    assert p.duration_s == pytest.approx(est.t[-1] - est.t[0])


# -- the command line ----------------------------------------------------------------------------

def test_cli_synth_estimate_validate(tmp_path, capsys):
    rec, truth, sj = tmp_path / "r.csv", tmp_path / "truth.csv", tmp_path / "s.json"
    assert main(["synth", str(rec), "--truth", str(truth), "--design", "paper-f2", "--noise", "0.05",
                 "--bias", "0.4,-0.3,0.5", "--bits", "12", "--seed", "1", "--json", str(sj)]) == 0
    assert rec.read_text().splitlines()[0] == "t,ax,ay,az"
    assert truth.read_text().splitlines()[0] == "t,x_mm,z_mm,rpm"
    s = json.loads(sj.read_text())
    assert s["sensor"]["fs_hz"] == 300.0 and s["clipped_samples"] == 0 and s["profile"]["kind"] == "updown"
    ej, ec = tmp_path / "e.json", tmp_path / "e.csv"
    assert main(["estimate", str(rec), "--json", str(ej), "--csv", str(ec)]) == 0
    assert "x steady amplitude (mm)" in capsys.readouterr().out
    e = json.loads(ej.read_text())
    assert set(e["metrics"]) == set(TABLE2_KEYS)
    assert {"rpm_max", "rpm_steady", "valid_from_s", "valid_to_s", "valid_fraction"} <= set(e["spin"])
    est = np.genfromtxt(ec, delimiter=",", names=True)
    tru = np.genfromtxt(truth, delimiter=",", names=True)
    assert list(est.dtype.names) == ["t", "x_mm", "z_mm", "rpm"] and np.array_equal(est["t"], tru["t"])
    assert np.isnan(est["rpm"][0]) and np.isfinite(est["rpm"][3000])
    st = (tru["t"] >= e["windows"]["steady_s"][0]) & (tru["t"] <= e["windows"]["steady_s"][1])
    assert e["metrics"]["x_ss_amp_mm"] == pytest.approx((tru["x_mm"][st].max() - tru["x_mm"][st].min()) / 2, rel=0.05)
    vj, vc = tmp_path / "v.json", tmp_path / "v.csv"
    assert main(["validate", str(rec), "--design", "paper-f2", "--json", str(vj), "--csv", str(vc)]) == 0
    out = capsys.readouterr().out
    assert "twin" in out and "measurement" in out and "abs. error" in out
    v = json.loads(vj.read_text())
    table = {r["measure"]: r for r in v["table"]}
    assert set(table) == set(TABLE2_KEYS) | {"rpm_steady"} and v["status"] == "ok"
    assert table["z_ss_amp_mm"]["abs_error"] < 0.05 * table["z_ss_amp_mm"]["twin"]
    assert vc.read_text().splitlines()[0] == "measure,twin,measurement,abs_error,twin_true"
    assert "twin (true)" in out and set(v["twin_through_chain"]["metrics"]) == set(TABLE2_KEYS)
    # A record written in g reads back the same with --units g.
    rg = tmp_path / "g.csv"
    assert main(["synth", str(rg), "--design", "paper-f2", "--noise", "0.05", "--bias", "0.4,-0.3,0.5",
                 "--bits", "12", "--seed", "1", "--units", "g"]) == 0
    eg = tmp_path / "eg.json"
    assert main(["estimate", str(rg), "--units", "g", "--json", str(eg)]) == 0
    g = json.loads(eg.read_text())
    for k in TABLE2_KEYS:
        assert g["metrics"][k] == pytest.approx(e["metrics"][k], rel=1e-6), k


def test_cli_record_writes_a_rerun_file(tmp_path, record_csv):
    from twin.recording import RecordingReader
    rrd = tmp_path / "v.rrd"
    assert main(["validate", str(record_csv), "--record", str(rrd)]) == 0
    r = RecordingReader(rrd)
    chain, exact = "twin_through_the_chain", "twin_exact"
    assert {"/displacement/x/estimate", f"/displacement/x/{chain}", f"/displacement/x/{exact}", "/spin/estimate",
            f"/spin/{chain}", f"/spin/{exact}"} <= r.entities
    t, rpm = r.series(f"spin/{exact}", "time")
    assert rpm.max() == pytest.approx(900, rel=0.02)
    # What the table compares is plotted: the twin through the same chain, close to the estimate.
    _, x_est = r.series("displacement/x/estimate", "time")
    _, x_chain = r.series(f"displacement/x/{chain}", "time")
    ok = np.isfinite(x_est) & np.isfinite(x_chain)
    assert ok.sum() > 100
    assert "| RMS x estimate - twin through the chain [mm] |" in r.text()


def test_estimate_draws_the_truth_beside_it(tmp_path, capsys):
    from twin.recording import RecordingReader
    rec, rrd = tmp_path / "s.csv", tmp_path / "e.rrd"
    assert main(["synth", str(rec), "--seed", "2"]) == 0
    assert main(["estimate", str(rec), "--truth", str(tmp_path / "s.truth.csv"), "--record", str(rrd)]) == 0
    r = RecordingReader(rrd)
    assert {"/displacement/x/truth", "/displacement/z/truth", "/spin/truth"} <= r.entities
    rms = float(r.text().split("| RMS x estimate - truth [mm] | ")[1].split(" |")[0])
    assert 0 < rms < 5.0
    capsys.readouterr()
    assert main(["estimate", str(rec), "--truth", str(tmp_path / "s.truth.csv")]) == 2
    assert "--truth is drawn into the recording: give --record" in capsys.readouterr().err
    assert main(["estimate", str(rec), "--truth", str(rec), "--record", str(rrd)]) == 2
    assert "lacks column(s) x_mm, z_mm, rpm" in capsys.readouterr().err


def test_uneven_time_stamps_are_refused_or_resampled(tmp_path, mems, capsys):
    t = mems.record.t.copy()
    t[1::2] += 0.2 / 300  # every other sample 20 % late
    path = write_record(tmp_path / "uneven.csv", t, mems.record.acc)
    assert main(["estimate", str(path)]) == 2
    assert "uneven time stamps" in capsys.readouterr().err
    rec = read_record(path, resample=True)
    assert rec.fs_hz == pytest.approx(300.0, rel=1e-3) and "resampled" in rec.note
    j = tmp_path / "u.json"
    assert main(["estimate", str(path), "--resample", "--json", str(j)]) == 0
    assert "resampled by cubic spline" in json.loads(j.read_text())["record"]["note"]


def test_record_without_t_uses_fs(tmp_path, mems, capsys):
    path = write_record(tmp_path / "not.csv", mems.record.t, mems.record.acc, header=("ax", "ay", "az"))
    rec = read_record(path, fs_hz=300.0)
    assert rec.t[1] == pytest.approx(1 / 300) and rec.acc.shape == mems.record.acc.shape
    assert main(["estimate", str(path)]) == 2
    assert "no t column; give the sample rate with --fs" in capsys.readouterr().err


def test_a_byte_order_mark_does_not_hide_the_t_column(tmp_path, record_csv, capsys):
    # Excel's "CSV UTF-8" starts the file with a BOM; read as plain UTF-8 the first column is named
    # "\ufefft", the record seems to have no t column, and --fs 250 on a 300 Hz record was accepted.
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + record_csv.read_bytes())
    rec = read_record(path)
    assert rec.fs_hz == pytest.approx(300.0) and rec.t[1] == pytest.approx(1 / 300)
    assert main(["estimate", str(path), "--fs", "250"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--fs 250 Hz disagrees with the time stamps (300 Hz)" in err and len(err.splitlines()) == 1


def _variant(tmp_path, record_csv, name, edit):
    lines = record_csv.read_text().splitlines()
    p = tmp_path / name
    p.write_text("\n".join(edit(lines)) + "\n")
    return p


def _tone_record(tmp_path, fs, f, duration=20.0):
    t = np.arange(0, duration, 1 / fs)
    env = np.clip(t / 2, 0, 1)
    acc = np.column_stack([env * np.sin(2 * np.pi * f * t), 0 * t, GRAVITY + env * np.cos(2 * np.pi * f * t)])
    return write_record(tmp_path / f"tone{fs:g}.csv", t, acc)


BAD = [
    ("missing.csv", None, [], "not found"),
    ("cols.csv", lambda L: ["t,ax,az"] + [",".join(r.split(",")[:2] + r.split(",")[3:]) for r in L[1:]], [],
     "lacks column(s) ay; found t, ax, az"),
    ("text.csv", lambda L: L[:50] + [L[50].replace(L[50].split(",")[2], "abc", 1)] + L[51:], [],
     "line 51: column ay is not a number: 'abc'"),
    ("nan.csv", lambda L: L[:9] + ["0.03,nan,0,9.81"] + L[10:], [], "line 10: column ax is 'nan'"),
    ("hole.csv", lambda L: L[:20] + [""] + L[20:], [], "line 21 is empty"),
    ("blank.csv", lambda L: L[:20] + [L[20].split(",")[0] + ",,0,0"] + L[21:], [], "line 21: column ax is empty"),
    ("short_row.csv", lambda L: L[:30] + ["0.1,0"] + L[31:], [], "line 31 has 2 cells; the header has 4"),
    ("back.csv", lambda L: L[:100] + [L[102], L[101]] + L[103:], [], "time stamps must increase: line 102"),
    ("short.csv", lambda L: L[:301], [], "record is too short: 300 samples"),
    ("empty.csv", lambda L: [], [], "is empty"),
    ("dup.csv", lambda L: ["t,ax,ay,az,ax"] + [r + ",0" for r in L[1:]], [], "duplicate column(s) ax"),
    ("fs.csv", lambda L: L, ["--fs", "250"], "--fs 250 Hz disagrees with the time stamps (300 Hz)"),
    ("win.csv", lambda L: L, ["--steady", "15:30"], "steady window 15:30 s lies outside the record"),
    ("order.csv", lambda L: L, ["--order", "0"], "--order must be >= 1"),
]


@pytest.mark.parametrize("name, edit, extra, text", BAD, ids=[b[0] for b in BAD])
def test_bad_records_are_one_line_and_status_2(tmp_path, record_csv, capsys, name, edit, extra, text):
    path = tmp_path / name if edit is None else _variant(tmp_path, record_csv, name, edit)
    out = tmp_path / "out.json"
    assert main(["estimate", str(path), "--json", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert text in err and len(err.splitlines()) == 1
    assert not out.exists()  # nothing written


def test_sample_rates_too_low_are_refused(tmp_path, capsys):
    # 30 Hz cannot carry the 20 Hz low-pass; at 50 Hz a 22 Hz spin is above 0.8 x Nyquist (aliasing).
    for path, text in ((_tone_record(tmp_path, 30.0, 10.0), "too low for the 20 Hz low-pass"),
                       (_tone_record(tmp_path, 50.0, 22.0), "too low for the spin frequency")):
        assert main(["estimate", str(path)]) == 2
        err = capsys.readouterr().err.strip()
        assert text in err and len(err.splitlines()) == 1


def test_exit_status_and_no_traceback_from_the_shell(tmp_path):
    out = tmp_path / "v.json"
    p = subprocess.run([sys.executable, "-m", "twin", "validate", str(tmp_path / "nope.csv"), "--json", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "not found" in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and not out.exists()


def test_record_api_rejects_directories_and_units(tmp_path):
    with pytest.raises(Exception, match="is a directory"):
        read_record(tmp_path)
    with pytest.raises(Exception, match="unknown units 'mg'"):
        read_record(tmp_path / "x.csv", units="mg")
    r = Record(t=np.arange(3) / 300.0, acc=np.zeros((3, 3)), fs_hz=300.0)
    with pytest.raises(Exception, match="record is too short"):
        estimate(r)


def test_synthetic_record_times_are_the_simulation_times_when_it_steps_finer():
    """At 100 Hz the twin steps at 5 ms (n = 2): sample k of the record is at k / fs, not k n / fs."""
    from twin import load_model
    from twin.measurement.sensor import SensorModel, synthesize
    from twin.core.profiles import SpinProfile

    syn = synthesize(load_model(), profile=SpinProfile(rpm=300, duration_s=2.0), sensor=SensorModel(fs_hz=100))
    t = syn.record.t
    assert t[-1] == pytest.approx(2.0) and np.allclose(np.diff(t), 0.01)
    np.testing.assert_array_equal(t, syn.trajectory.t[::2])


# -- damaged records: clipping, spikes, unit mistakes, spin above the low-pass, short windows ----

def _one_line_refusal(capsys, argv, *texts):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for text in texts:
        assert text in err, err
    return err


def _reread(mems, **sensor):
    """The mems record's true accelerations read again through another sensor."""
    return SensorModel(**{"noise_m_s2": 0.05, "bits": 12, "bias_m_s2": (0.4, -0.3, 0.5), "seed": 3, **sensor}).read(
        mems.trajectory.acc)[0]


def test_a_clipped_record_is_refused_naming_axis_samples_and_level(tmp_path, mems, capsys):
    # A +-2 g sensor on a 4 g vibration: the steady x read 2.71 mm against 4.47 true, and validate
    # then blamed the twin (63 % off). Refused by estimate and validate, with and without --range.
    path = write_record(tmp_path / "clip.csv", mems.record.t, _reread(mems, range_g=2.0))
    err = _one_line_refusal(capsys, ["estimate", str(path)], "is clipped", "ax: ", "flat tops at +19.61 m/s^2 (+2 g)",
                            "-19.61 m/s^2 (-2 g)", "az: ", "record with a wider sensor range")
    assert int(err.split("ax: ")[1].split(" samples")[0]) > 500
    _one_line_refusal(capsys, ["validate", str(path)], "is clipped")
    _one_line_refusal(capsys, ["estimate", str(path), "--range", "2"], "at +19.61 m/s^2 (+2 g), the full scale")
    _one_line_refusal(capsys, ["estimate", str(path), "--range", "1.5"], "beyond the sensor's +-1.5 g full scale")
    # Light clipping: the record's largest reading is 5.1 g (az, with gravity); a 4.6 g sensor cuts
    # 10 % off its crests (z steady amplitude +3.8 %) and is still caught.
    t = mems.record.t
    with pytest.raises(Exception, match=r"az: \d+ samples in flat tops at \+45.11 m/s\^2"):
        inspect_samples(t, _reread(mems, range_g=4.6))


def test_a_clean_record_whose_peaks_repeat_is_not_clipped(mems, record_csv):
    t = np.arange(0, 20, 1 / 300)
    q = 2 * 10 * STANDARD_G / 2 ** 12  # a 12-bit +-10 g DAQ
    quant = lambda a: np.round(a / q) * q  # noqa: E731
    # 15 Hz locked to a 300 Hz clock: every crest is the same single sample, 300 times over.
    locked = np.column_stack([quant(40 * np.sin(2 * np.pi * 15 * t)), 0 * t, quant(GRAVITY + 40 * np.cos(2 * np.pi * 15 * t))])
    # 1 Hz at 2 m/s^2: the quantisation flattens each crest over a dozen samples (one quantum in).
    slow = np.column_stack([quant(2 * np.sin(2 * np.pi * t)), 0 * t, quant(GRAVITY + 0 * t)])
    for acc in (locked, slow):
        assert inspect_samples(t, acc)[1]["clipping"] == "no flat tops at the extremes"
    assert read_record(record_csv, range_g=10.0).checks["clipping"] == "none at the +-10 g full scale"


def test_single_sample_spikes_are_refused_or_mended(tmp_path, mems, capsys):
    # One glitch sample at 10 g in the steady hold read 11.22 mm instead of 4.36 and 1165 rpm.
    acc = mems.record.acc.copy()
    i = int(round(9.5 * 300))
    acc[i, 0] = 10 * STANDARD_G
    path = write_record(tmp_path / "glitch.csv", mems.record.t, acc)
    _one_line_refusal(capsys, ["estimate", str(path)], "1 single-sample spike(s) (ax 1)", "on ax at t = 9.5 s",
                      "+98.07 m/s^2 (+10 g)", "pass --despike")
    j = tmp_path / "d.json"
    assert main(["estimate", str(path), "--despike", "--json", str(j)]) == 0
    assert "despiked" in capsys.readouterr().out
    d = json.loads(j.read_text())
    assert [m["t_s"] for m in d["record"]["checks"]["despiked"]] == [pytest.approx(9.5)]
    clean = estimate(mems.record)
    for k in TABLE2_KEYS:
        assert d["metrics"][k] == pytest.approx(clean.metrics[k], rel=1e-3), k
    assert d["spin"]["rpm_max"] == pytest.approx(clean.spin["rpm_max"], rel=1e-3)
    # Three bad samples in a row are no isolated spike: refused even with --despike.
    acc[i:i + 3, 0] = np.array([5.0, 6.0, 4.5]) * STANDARD_G
    path = write_record(tmp_path / "burst.csv", mems.record.t, acc)
    _one_line_refusal(capsys, ["estimate", str(path), "--despike"], "ax has outliers from t = 9.49", "not single samples")


def test_clean_records_pass_the_spike_and_clipping_checks(mems):
    # The false-positive check, in small (scripts/measurement_accuracy.py --checks measures it on
    # 1,350 records): noise from none to 0.2 m/s^2 RMS, 0 to 16 bits, three seeds.
    t = mems.record.t
    for (noise, bits), seed in itertools.product([(0.0, 0), (0.005, 16), (0.02, 16), (0.05, 12), (0.2, 12)], range(3)):
        checks = inspect_samples(t, _reread(mems, noise_m_s2=noise, bits=bits, seed=seed))[1]
        assert checks["spikes"] == "none" and checks["clipping"] == "no flat tops at the extremes", (noise, seed)
    # A force that changes at once (a motor switched off) steps the acceleration: not a spike; kept, and said.
    acc = _reread(mems, noise_m_s2=0.005, bits=16)
    acc[t >= 12.0, 0] += 3.0
    checks = inspect_samples(t, acc)[1]
    assert checks["spikes"] == "none" and "on ax at t = 12 s" in checks["steps"]


def test_a_friction_damped_record_passes_and_a_glitch_in_it_is_still_refused(tmp_path, capsys):
    # washer2d_sidemotor's friction dampers step az by 4F/m (5.1 m/s^2) at every reversal and stick for a few
    # samples through the resonance (t = 0.96 s): a real machine's acceleration, not damage.
    rec, ej, vj = tmp_path / "sm.csv", tmp_path / "e.json", tmp_path / "v.json"
    m = ["--model", "washer2d_sidemotor"]
    assert main(["synth", str(rec), *m]) == 0
    assert main(["estimate", str(rec), "--json", str(ej)]) == 0
    clean = json.loads(ej.read_text())
    checks = clean["record"]["checks"]
    assert checks["spikes"] == "none" and "friction damper reversing" in checks["steps"]
    assert "short pulse(s)" in checks["pulses"] and re.search(r"az \d+(\.\d+)? m/s\^2", checks["pulses"])
    assert main(["validate", str(rec), *m, "--json", str(vj)]) == 0
    assert json.loads(vj.read_text())["status"] == "ok"
    capsys.readouterr()
    # A full-scale glitch on either axis is still refused, by estimate and validate, and --despike mends it.
    r = read_record(rec)
    i = int(round(9.5 * 300))
    for j, name in ((0, "ax"), (2, "az")):
        acc = r.acc.copy()
        acc[i, j] = 10 * STANDARD_G
        path = write_record(tmp_path / f"glitch_{name}.csv", r.t, acc)
        _one_line_refusal(capsys, ["estimate", str(path)], f"1 single-sample spike(s) ({name} 1)", "pass --despike")
        _one_line_refusal(capsys, ["validate", str(path), *m], "single-sample spike")
    assert main(["estimate", str(path), "--despike", "--json", str(ej)]) == 0
    mended = json.loads(ej.read_text())["metrics"]
    for k in TABLE2_KEYS:
        assert mended[k] == pytest.approx(clean["metrics"][k], rel=1e-3), k
    # Three bad samples in a row on the friction axis: refused even with --despike.
    acc[i:i + 3, 2] = r.acc[i:i + 3, 2] + np.array([5.0, 6.0, 4.5]) * STANDARD_G
    path = write_record(tmp_path / "burst.csv", r.t, acc)
    _one_line_refusal(capsys, ["estimate", str(path), "--despike"], "az has outliers from t = 9.4",
                      "not single samples")


def test_unit_mistakes_are_refused(tmp_path, mems, capsys):
    t, acc = mems.record.t, mems.record.acc
    in_g = write_record(tmp_path / "g.csv", t, acc / STANDARD_G)
    _one_line_refusal(capsys, ["estimate", str(in_g)], "looks like it is in g, not m/s^2: gravity reads 1.0",
                      "pass --units g")
    assert main(["estimate", str(in_g), "--units", "g"]) == 0
    assert "units g consistent" in capsys.readouterr().out
    _one_line_refusal(capsys, ["estimate", str(write_record(tmp_path / "ms2.csv", t, acc)), "--units", "g"],
                      "looks like it is in m/s^2, not g: gravity reads 10.3", "leave out --units g")
    # Gravity removed (mean 0): nothing to judge the units by; accepted, and said.
    flat = write_record(tmp_path / "flat.csv", t, acc - acc.mean(axis=0))
    assert main(["estimate", str(flat)]) == 0
    assert "no gravity in the record" in capsys.readouterr().out and "units not checked" in read_record(flat).checks["units"]


def test_spin_above_the_lowpass_is_refused_with_the_cutoff_that_would_do(tmp_path, capsys):
    # At 1500 rpm (25 Hz) the 20 Hz low-pass cut the measured steady x to 1.04 mm (4.46 true).
    rec = tmp_path / "fast.csv"
    assert main(["synth", str(rec), "--rpm", "1500", "--range", "20", "--machine", "model"]) == 0
    out = capsys.readouterr().out
    true_x = float(out.split("x steady amplitude (mm)")[1].split()[0])
    _one_line_refusal(capsys, ["estimate", str(rec)], "spin frequency 24.8 Hz (1487 rpm)", "below 0.95",
                      "too close to the 20 Hz low-pass; raise --lowpass to at least 37 Hz")
    j = tmp_path / "v.json"
    assert main(["validate", str(rec), "--lowpass", "40", "--machine", "model", "--json", str(j)]) == 0
    v = json.loads(j.read_text())
    table = {r["measure"]: r for r in v["table"]}
    assert v["measurement"]["chain"]["gain_at_steady_speed"] >= 0.95
    assert table["x_ss_amp_mm"]["measurement"] == pytest.approx(true_x, rel=0.05)
    # Like with like: the twin through the same 40 Hz chain, against the record through it.
    assert table["x_ss_amp_mm"]["abs_error"] < 0.005 * true_x
    assert table["x_ss_amp_mm"]["twin_true"] == pytest.approx(true_x, rel=0.01)


def test_steady_windows_shorter_than_five_periods_and_half_a_second_are_refused(mems, tmp_path, record_csv, capsys):
    with pytest.raises(Exception, match=r"steady window 10:10.0067 s is too short: 0.00667 s \(3 samples\)"):
        estimate(mems.record, steady=(10.0, 10.0 + 2 / 300))
    _one_line_refusal(capsys, ["validate", str(record_csv), "--steady", "10:10.4"], "steady window 10:10.4 s is too short",
                      "at least 0.5 s (the longer of 5 spin periods at 89")
    assert estimate(mems.record, steady=(10.0, 10.5)).steady_s == (10.0, 10.5)
    with pytest.raises(Exception, match="holds no valid spin-speed estimate"):
        estimate(mems.record, steady=(18.0, 19.0))  # the drum has stopped


def test_the_twin_is_refused_where_it_cannot_be_put_through_the_chain(twin_model, mems):
    est = estimate(mems.record)
    short = simulate(twin_model, preset("paper"), profile=SpinProfile(duration_s=10.0))[0]
    with pytest.raises(Exception, match="cannot be put through the chain like the record: its run ends at 10 s"):
        twin_through_chain(est, short)
