"""The drive's signals and the unbalance estimator (twin.sim.drive, twin.measurement.drive,
drive_reading, torque_ripple, unbalance): fits on analytic records, refusals by name, the twin's drive
torque and the estimator against an independent solution (tests/reference_drive.py), `twin unbalance`."""

import csv
import json
import math

import numpy as np
import pytest

from reference_drive import Drive, reference_drive
from twin import SpinProfile, load_model
from twin.cli import main
from twin.core.errors import InputError
from twin.core.units import RPM
from twin.measurement import torque_ripple as tr
from twin.measurement.drive import DriveRecord, DriveSensor, measurement_profile, synthesize_drive
from twin.measurement.drive_reading import read_drive_record
from twin.measurement.unbalance import check_units, estimate_unbalance, raw_estimate, sticking_rpm
from twin.model.twin_model import default_machine

G = 9.81
PROFILE = measurement_profile(plateau_rpm=90.0, plateau_s=6.0, ramp_s=1.5)


def analytic(u_kg_m=0.2, inertia=0.35, phase=0.7, noise=0.0, seed=0, fs=200.0, profile=PROFILE, ripple_hz=None,
             speed_scale=1.0):
    """A drive record without a suspension: torque = J w' + m_u g r cos(psi + phase) + 0.05 N m (+ noise),
    each reading its mean over the sample period before it (as twin.sim.drive's), the speed exact (times
    speed_scale); ripple_hz: the ripple at that frequency instead (speed and torque out of step)."""
    k = 20
    fine = np.arange(int(round(profile.duration_s * fs * k)) + 1) / (fs * k)
    w = profile.omega(fine)
    psi = np.concatenate(([0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(fine))))
    arg = psi + phase if ripple_hz is None else 2 * math.pi * ripple_hz * fine + phase
    load = u_kg_m * G * np.cos(arg) + 0.05
    mean_load = np.concatenate(([load[0]], (np.add.reduceat(0.5 * (load[1:] + load[:-1]), np.arange(0, fine.size - 1, k))
                                            / k)))
    t, ws = fine[::k], w[::k]
    torque = inertia * np.concatenate(([profile.domega(0.0)], np.diff(ws) * fs)) + mean_load[:t.size]
    torque = torque + noise * np.random.default_rng(seed).standard_normal(t.size)
    return DriveRecord(t=t, speed_rpm=ws / RPM * speed_scale, torque_Nm=torque, fs_hz=fs, source="analytic")


def write(path, columns):
    names = list(columns)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*(columns[n] for n in names)):
            w.writerow([repr(float(v)) for v in row])
    return path


# -- the fits -------------------------------------------------------------------------------------

def test_the_fits_recover_an_analytic_record():
    raw = raw_estimate(analytic(), 0.25)
    assert raw.unbalance_kg_m == pytest.approx(0.2, rel=2e-4)  # the angle from the trapezoid of the speed
    assert raw.angle_rad == pytest.approx(0.7, abs=2e-3)
    assert raw.inertia.inertia_kg_m2 == pytest.approx(0.35, rel=1e-4)
    assert raw.plateau_rpm == pytest.approx(90.0, abs=0.1)  # the approach is within 0.3 rpm when the fit starts
    assert raw.tau_s == pytest.approx(0.5, rel=1e-2) and raw.ramp_rpm == pytest.approx(150.0, abs=0.5)
    assert raw.spans.plateau.start_s > tr.SETTLE_S and raw.spans.plateau.end_s <= PROFILE.plateau_s


def test_the_fits_sigma_is_the_scatter_over_noise_seeds():
    """Over 40 noise seeds (0.3 N m RMS) the estimates scatter as their sigma says (within the +-25 % a
    standard deviation of 40 draws may stray by, twice its standard error)."""
    raws = [raw_estimate(analytic(noise=0.3, seed=s), 0.25) for s in range(40)]
    u = np.array([r.unbalance_kg_m for r in raws])
    assert abs(u.mean() - 0.2) < 3 * u.std() / math.sqrt(u.size)
    for got, sigma in ((u, [r.unbalance_kg_m_sigma for r in raws]),
                       (np.array([r.inertia.inertia_kg_m2 for r in raws]), [r.inertia.sigma_kg_m2 for r in raws]),
                       (u, [r.ripple.sigma_white_Nm / G for r in raws])):
        assert got.std(ddof=1) == pytest.approx(np.mean(sigma), rel=0.25)


def test_the_drive_sensor_reads_edges_and_a_quantised_torque():
    s = DriveSensor(counts_per_rev=144, speed_resolution_rpm=0.1, torque_noise_Nm=0.0, torque_bits=8,
                    torque_range_Nm=10.0)
    t_sim = np.arange(0, 2.0, 1e-3)
    speed = s.read_speed(t_sim, 90.04 * RPM * t_sim, t_sim[::5])
    assert np.all(speed[:2] == 0.0)  # no two edges yet
    assert np.all(speed[t_sim[::5] > 0.05] == pytest.approx(90.0))  # 90.04 rpm read to 0.1 rpm
    q, clipped = s.read_torque(np.array([0.03, 11.0, -3.3]))
    assert clipped == 1 and q[1] == 10.0 and q[0] == 0.0 and abs(q[2] + 3.3) <= s.torque_lsb_Nm / 2


# -- refusals ---------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def clean():
    return analytic(u_kg_m=0.19, noise=0.05)


def _columns(rec):
    return {"t": rec.t, "speed_rpm": rec.speed_rpm, "torque_Nm": rec.torque_Nm}


@pytest.mark.parametrize("damage, message", [
    (lambda c: {k: v for k, v in c.items() if k != "torque_Nm"}, "lacks column(s) torque_Nm"),
    (lambda c: {**c, "torque_Nm": np.where(np.arange(c["t"].size) == 7, np.nan, c["torque_Nm"])}, "line 9: column torque_Nm is 'nan'"),
    (lambda c: {k: v[:40] for k, v in c.items()}, "needs at least 50"),
    (lambda c: {**c, "t": c["t"] * np.where(np.arange(c["t"].size) > 100, 1.02, 1.0)}, "uneven time stamps"),
    (lambda c: {**c, "torque_Nm": np.minimum(c["torque_Nm"], 1.5)}, "torque_Nm is clipped"),
    (lambda c: {**c, "ax": c["t"] * 0}, "has ax but not az"),
    (lambda c: {**c, "ax": 0.01 * np.sin(c["t"]), "az": np.full(c["t"].size, 1.0)}, "looks like it is in g"),
])
def test_a_damaged_record_is_refused_by_name(tmp_path, clean, damage, message):
    path = write(tmp_path / "rec.csv", damage(_columns(clean)))
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        read_drive_record(path)


@pytest.mark.parametrize("record, message", [
    (lambda: analytic(profile=SpinProfile(kind="ramp", rpm=200, tau_s=4.0, duration_s=6.0)),
     "no constant-speed plateau: the speed never stays constant above 10 rpm; "),
    (lambda: analytic(profile=measurement_profile(plateau_rpm=90.0, plateau_s=3.5, ramp_s=3.0)),
     "no constant-speed plateau long enough: the longest lasts 1.36 s"),
    (lambda: analytic(profile=measurement_profile(plateau_rpm=45.0, plateau_s=8.0, ramp_s=1.5)),
     "below the speed at which the laundry sticks"),
    (lambda: analytic(ripple_hz=2.2), "speed and torque out of step"),
    (lambda: analytic(profile=measurement_profile(plateau_rpm=120.0, plateau_s=6.0, ramp_s=1.5), speed_scale=RPM),
     "is speed_rpm in rad/s"),
    (lambda: analytic(speed_scale=RPM), "the record's highest speed is 15.4 rpm: is speed_rpm in rpm"),
])
def test_a_record_without_what_the_estimate_needs_is_refused(record, message):
    with pytest.raises(InputError, match=message):
        raw_estimate(record(), 0.25)


def test_a_torque_in_other_units_is_refused(twin_model):
    machine = default_machine(twin_model)
    check_units(raw_estimate(analytic(), 0.25), twin_model, twin_model.design, machine)  # N m: accepted
    scaled = analytic()
    scaled = DriveRecord(scaled.t, scaled.speed_rpm, 1e3 * scaled.torque_Nm, scaled.fs_hz, source="mNm")
    with pytest.raises(InputError, match="is torque_Nm in N m"):
        check_units(raw_estimate(scaled, 0.25), twin_model, twin_model.design, machine)
    slow = analytic(inertia=3.0)  # a drum ten times heavier than the model's: a torque scale off
    with pytest.raises(InputError, match="are torque_Nm in N m and speed_rpm in rpm"):
        check_units(raw_estimate(slow, 0.25), twin_model, twin_model.design, machine)


def test_the_sticking_speed_is_where_the_laundry_weighs_nothing():
    assert sticking_rpm(0.25) == pytest.approx(59.81, abs=0.01)
    assert (sticking_rpm(0.25) * RPM) ** 2 * 0.25 == pytest.approx(G)


# -- the twin against the independent reference ------------------------------------------------------

@pytest.fixture(scope="module")
def against_reference(twin_model):
    """washer2d on the rig machine with 1.2 kg, gravity on: the twin's drive run and the reference's."""
    machine = default_machine(twin_model).replace(unbalance_mass_kg=1.2)
    syn = synthesize_drive(twin_model, twin_model.design, machine, PROFILE, DriveSensor(seed=3))
    traj = syn.trajectory
    ref = reference_drive(twin_model.design, machine, PROFILE, traj.t)
    return twin_model, machine, syn, ref


def test_the_drive_torque_is_the_reference_torque(against_reference):
    """The torque of each step (its mean over the step) against the reference's exact mean there: on the
    plateau within 0.01 N m of a 2.9 N m ripple (measured 0.0056), in 50 ms blocks over the whole run
    within 0.05 N m (0.027: at the ramp's start, where the command's slope jumps inside a step)."""
    _, machine, syn, (x, z, beta, w, torque, q) = against_reference
    traj = syn.trajectory
    dt = traj.dt
    mean = np.diff(q) / dt
    plateau = (traj.t[1:] > 2.5) & (traj.t[1:] < PROFILE.plateau_s - 0.1)
    assert np.abs(traj.drive_torque[1:] - mean)[plateau].max() < 0.01
    n = int(round(0.05 / dt))
    twin_blocks = np.add.reduceat(traj.drive_torque[1:], np.arange(0, mean.size, n))[:-1] / n
    ref_blocks = np.add.reduceat(mean, np.arange(0, mean.size, n))[:-1] / n
    assert np.abs(twin_blocks - ref_blocks)[1:].max() < 0.05
    assert np.abs(traj.x - x).max() < 1e-6 and np.abs(traj.spin - w).max() < 0.01  # m, rad/s


def _reference_record(traj, ref, source: str) -> DriveRecord:
    """The reference solution's drum angle and mean torque over each step, read by the drive's sensor
    (0.1 N m noise, seed 3) at its sample rate."""
    _, _, beta, _, torque, q = ref
    sensor = DriveSensor(seed=3)
    idx = np.arange(0, traj.t.size, int(round(1 / (sensor.fs_hz * traj.dt))))
    mean = np.concatenate(([torque[0]], np.diff(q) / traj.dt))
    return DriveRecord(t=traj.t[idx], speed_rpm=sensor.read_speed(traj.t, beta, traj.t[idx]),
                       torque_Nm=sensor.read_torque(mean[idx])[0], fs_hz=sensor.fs_hz, source=source)


def test_the_estimate_of_a_reference_record_is_its_unbalance(against_reference):
    """The reference's speed and torque through the drive's sensor (0.1 N m noise, seed 3), estimated on
    the twin: the unbalance within 1 % (measured +0.03 %, sigma 0.21 %), the inertia within 3 % (measured
    +0.5 %, sigma 0.9 %), the angle within 2 degrees (measured 0.04)."""
    twin, machine, syn, ref = against_reference
    record = _reference_record(syn.trajectory, ref, "reference")
    est = estimate_unbalance(record, twin, twin.design, default_machine(twin))
    assert est.unbalance_kg == pytest.approx(1.2, rel=0.01)
    assert est.inertia_kg_m2 == pytest.approx(syn.truth["inertia_kg_m2"], rel=0.03)
    assert abs(math.remainder(est.angle_rad - machine.unbalance_angle_rad, 2 * math.pi)) < math.radians(2)
    assert 0 < est.unbalance_kg_sigma < 0.01


def test_a_drive_records_run_is_the_full_runs_series_without_the_cabinets_loads():
    """simulate(detail="drive"), what the measurement's runs ask for, gives the full run's drum, tub,
    accelerometer and drive torque bit for bit, without the tensions and the feet's loads it does not read;
    the drum's inertia, read off its line in the unbalance's mass (DrumInertia), is the compiled model's to
    rounding at another mass and angle, and the line refuses a machine it was not made for."""
    from twin.measurement.drive import DrumInertia, drum_inertia
    from twin.sim.simulation import SimOptions, simulate

    twin = load_model("washer3d_floor")
    machine = default_machine(twin).replace(unbalance_mass_kg=1.1)
    profile = measurement_profile(plateau_rpm=90.0, plateau_s=0.3, ramp_s=0.2)
    full, drive = (simulate(twin, twin.design, machine, profile, SimOptions(gravity=True), detail=d)[0]
                   for d in ("full", "drive"))
    for key in ("t", "x", "z", "angle", "spin", "acc", "force", "drive_torque"):
        np.testing.assert_array_equal(getattr(drive, key), getattr(full, key), err_msg=key)
    assert (drive.status, drive.message) == (full.status, full.message) and drive.tension.size == 0
    assert "cabinet_load_N" in full.extra and "cabinet_load_N" not in drive.extra
    line = DrumInertia.of(twin, twin.design, default_machine(twin))
    other = machine.replace(unbalance_angle_rad=machine.unbalance_angle_rad + 2.0)
    for m in (machine, other):
        assert line.at(twin.design, m) == pytest.approx(drum_inertia(twin, twin.design, m), rel=1e-12)
    assert line.slope_m2 == pytest.approx(machine.unbalance_radius_m ** 2, rel=0.01)  # m r^2, and its own inertia
    with pytest.raises(ValueError, match="not the one the line was made for"):
        line.at(twin.design, machine.replace(group_mass_kg=machine.group_mass_kg + 1))
    with pytest.raises(InputError, match="detail must be"):
        simulate(twin, twin.design, machine, profile, detail="metrics")


# -- a PI speed loop, its torque limit binding, against the reference ----------------------------------
PI = dict(speed_kp_Nms=13.0, speed_ki_Nm=240.0, motor_torque_limit_Nm=6.0)


@pytest.fixture(scope="module")
def pi_against_reference(twin_model):
    """washer2d on the rig machine with 1.2 kg and a soft PI drive (13 N m s/rad, 240 N m/rad: about 4 Hz)
    whose 6 N m limit binds on the ramp: the twin's drive run and the reference's with the same law."""
    machine = default_machine(twin_model).replace(unbalance_mass_kg=1.2, **PI)
    syn = synthesize_drive(twin_model, twin_model.design, machine, PROFILE, DriveSensor(seed=3))
    traj = syn.trajectory
    drive = Drive(kv=PI["speed_kp_Nms"], ki=PI["speed_ki_Nm"], limit=PI["motor_torque_limit_Nm"])
    return twin_model, machine, syn, reference_drive(twin_model.design, machine, PROFILE, traj.t, drive,
                                                     max_step=traj.dt)


def test_a_pi_drive_with_its_limit_binding_is_the_reference(pi_against_reference):
    """The PI drive (twin.model.drive_loop: the spin servo as its P term, an integrated-velocity actuator as
    its I term, each and their sum clipped to the limit) against the reference's equations with the same
    clamps, at the run's 5 ms: the torque of each step on the plateau within 0.005 N m of a 6.4 N m peak-to-
    peak ripple (measured 0.0024); in 50 ms means over the whole run within 0.06 N m (0.041, where the limit
    binds inside a step on the ramp: the step's mean is clipped, not its force at each instant); the drum
    within 0.01 rad/s (0.0047) and 0.001 rad (0.0004), the tub within 1e-5 m (2.3e-6). The limit binds, and
    the speed ripples: +-1.4 rpm on the plateau (measured 2.8 rpm peak to peak), the stiff servo's +-0.4."""
    _, machine, syn, (x, z, beta, w, torque, q) = pi_against_reference
    traj = syn.trajectory
    mean = np.diff(q) / traj.dt
    plateau = (traj.t[1:] > 2.5) & (traj.t[1:] < PROFILE.plateau_s - 0.1)
    assert np.abs(traj.drive_torque[1:] - mean)[plateau].max() < 0.005
    n = int(round(0.05 / traj.dt))
    twin_blocks = np.add.reduceat(traj.drive_torque[1:], np.arange(0, mean.size, n))[:-1] / n
    ref_blocks = np.add.reduceat(mean, np.arange(0, mean.size, n))[:-1] / n
    assert np.abs(twin_blocks - ref_blocks)[1:].max() < 0.06
    assert np.abs(traj.spin - w).max() < 0.01 and np.abs(traj.angle - machine.unbalance_angle_rad - beta).max() < 1e-3
    assert np.abs(traj.x - x).max() < 1e-5
    assert np.count_nonzero(np.isclose(np.abs(traj.drive_torque[1:]), PI["motor_torque_limit_Nm"])) >= 20
    assert np.ptp(w[1:][plateau]) / RPM > 2.5


def test_the_estimate_of_a_pi_drives_record_takes_the_inertias_share_out(pi_against_reference):
    """The reference's PI record through the drive's sensor, estimated on the twin with that machine: within
    1 % (measured -0.08 %, sigma 0.45 %). The soft loop ripples the speed (+-1.1 rpm once per turn), and the
    drum's inertia takes J w' of the torque at the drum frequency (14 % of m_u g r): the torque's own ripple
    reads 5 % high at least (measured +10.3 %); the fit takes J w' out (the ramp's J times the fitted
    acceleration) and reads the load's within 3 % of the truth (-1.7 %: the suspension's share, which the
    twin corrects)."""
    twin, machine, syn, ref = pi_against_reference
    record = _reference_record(syn.trajectory, ref, "reference PI")
    est = estimate_unbalance(record, twin, twin.design, machine)
    assert est.unbalance_kg == pytest.approx(1.2, rel=0.01)
    truth = 1.2 * machine.unbalance_radius_m * G
    ripple = est.raw.ripple
    assert math.hypot(ripple.coef[2], ripple.coef[3]) / truth - 1 > 0.05  # the torque as read
    assert ripple.amplitude_Nm / truth == pytest.approx(1.0, abs=0.03)  # the load's
    assert ripple.inertia_Nm > 0.05 * truth and ripple.speed_ripple_rpm > 1.0


# -- the command line ---------------------------------------------------------------------------------

def test_twin_synth_and_twin_unbalance(tmp_path, capsys):
    rec, out = tmp_path / "drive.csv", tmp_path / "u.json"
    args = ["--set", "mu=0.4", "--plateau-rpm", "80", "--plateau-s", "6", "--rpm", "140", "--duration", "7.5",
            "--tau", "0.5"]
    assert main(["synth", str(rec), "--signals", "drive", *args]) == 0
    header = rec.read_text().splitlines()[0]
    assert header == "t,speed_rpm,torque_Nm"
    truth = (tmp_path / "drive.truth.csv").read_text().splitlines()[0]
    assert truth == "t,x_mm,z_mm,rpm,torque_Nm"
    capsys.readouterr()
    assert main(["unbalance", str(rec), "--json", str(out)]) == 0
    got = json.loads(out.read_text())
    for key in ("unbalance_kg_m", "unbalance_kg", "inertia_kg_m2"):
        assert key in got and key + "_sigma" in got
    assert got["unbalance_kg"] == pytest.approx(0.4, rel=0.03)
    assert "unbalance" in capsys.readouterr().out
    bad = write(tmp_path / "bad.csv", {"t": np.arange(200) / 200, "speed_rpm": np.full(200, 45.0),
                                       "torque_Nm": np.cos(np.arange(200) / 200 * 1.5 * 2 * math.pi)})
    assert main(["unbalance", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "no constant-speed plateau" in err
