"""The twin as a co-simulation FMU: fmpy, as the FMI master, drives it with twin's own spin profile and gets
`twin simulate`'s trajectory; the FMU carries its model; bad input and a missing twin are refused by name.

The comparison is short (2 s of the spin-up, 400 communication steps); scripts/fmu_check.py makes the 12 s one.
The tolerance is the target's 1e-6 (m, rad/s, rad, N); measured, the FMU's travel is within 1e-16 m of `twin
simulate`'s and its forces within 1e-12 N (rounding: fmpy interpolates its input table at times it sums, and
reads a point with the command of the step before, on which the suspension's forces do not depend).
"""

import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")  # the test extra installs it
pytest.importorskip("pythonfmu")

from fmpy.fmi2 import FMU2Slave  # noqa: E402

from twin.cli import main  # noqa: E402
from twin.core.errors import InputError, TwinError  # noqa: E402
from twin.core.metrics import rotation_vectors, stepping_margin, tub_in_cabinet  # noqa: E402
from twin.core.criteria import margins  # noqa: E402
from twin.core.profiles import SpinProfile  # noqa: E402
from twin.model.twin_model import default_machine, load_model  # noqa: E402
from twin.sim.cosim import CoSim, profile_commands  # noqa: E402
from twin.sim.rollout import spin_control  # noqa: E402
from twin.sim.simulation import SimOptions, simulate  # noqa: E402
from twin.studies.fmu import build_fmu, input_table  # noqa: E402
from twin.studies.fmu_slave import read_config, runs_of  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DURATION_S = 2.0
TOL = 1e-6


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """washer2d's FMU, built from a copy of the model that is gone before the FMU runs; its fmpy run and
    twin's own simulation of the same design, machine and profile."""
    tmp = tmp_path_factory.mktemp("fmu")
    source = tmp / "washer2d.xml"
    shutil.copy(ROOT / "models" / "washer2d.xml", source)
    twin = load_model(source)
    machine = default_machine(twin, None)
    profile = SpinProfile(duration_s=DURATION_S)
    built = build_fmu(twin, tmp / "washer2d.fmu", machine=machine)
    source.unlink()  # the FMU must carry its model, not point at it
    traj = simulate(twin, twin.design, machine, profile, SimOptions())[0]
    dt = built.timestep_s
    res = fmpy.simulate_fmu(str(built.path), stop_time=DURATION_S, output_interval=dt, input=input_table(profile, dt))
    return twin, machine, profile, traj, res, built


def test_fmpy_driving_the_fmu_gives_twin_simulates_trajectory(run):
    twin, machine, profile, traj, res, built = run
    assert traj.ok and len(res) == len(traj.t)
    assert np.max(np.abs(res["time"] - traj.t)) < 1e-9
    margin = stepping_margin(traj.f_hor, traj.f_ver, machine.machine_mass_kg, machine.friction)
    want = {"tub_x": traj.x, "tub_z": traj.z, "drum_speed_true": traj.spin, "drum_angle": traj.angle,
            "f_hor": traj.f_hor, "f_ver": traj.f_ver, "stepping_margin": margin,
            "stepping_margin_min": np.minimum.accumulate(margin)}
    errors = {k: float(np.max(np.abs(res[k] - v))) for k, v in want.items()}
    assert all(e < TOL for e in errors.values()), errors
    assert np.max(np.abs(traj.x)) > 5e-3 and np.max(traj.spin) > 60  # a real spin-up, not a rest


def test_the_motor_torque_is_the_trajectorys_drive_torque(run):
    """One definition of the motor torque: the FMU's is the drive's mean over the timestep that ended at
    each point, a trajectory's drive_torque (twin.sim.drive), within the target; on the spin-up's ramp
    it is not the servo's force at the point's instant (kv (u - g w) g with the command held)."""
    twin, machine, profile, traj, res, built = run
    assert np.max(np.abs(res["motor_torque_true"] - traj.drive_torque)) < TOL
    model = twin.compile(twin.design, machine)
    a = model.actuator(twin.contract.spin_actuator)
    u = spin_control(model, profile, traj.t + built.timestep_s / 2)
    instant = float(a.gainprm[0]) * (np.concatenate([u[:1], u[:-1]]) - float(a.gear[0]) * traj.spin) * float(a.gear[0])
    assert np.max(np.abs(instant - traj.drive_torque)[1:]) > 0.1 * np.max(np.abs(traj.drive_torque))


def test_cosim_runs_a_pi_drive_as_twin_simulate_does():
    """A machine with a PI speed loop and a torque limit that binds (washer2d, 13 N m s/rad, 240 N m/rad,
    15 N m): stepped with twin's commands, the drum, the tub and the motor torque are the trajectory's."""
    twin = load_model("washer2d")
    machine = default_machine(twin, None).replace(speed_kp_Nms=13.0, speed_ki_Nm=240.0, motor_torque_limit_Nm=15.0)
    profile = SpinProfile(duration_s=1.0)
    traj = simulate(twin, twin.design, machine, profile, SimOptions())[0]
    sim = CoSim(twin, twin.design, machine)
    speed, rate = profile_commands(profile, traj.t, sim.dt)
    rows = []
    for k in range(len(traj.t)):
        sim.set_inputs(float(speed[k]), float(rate[k]))
        rows.append(dict(sim.outputs()))
        if k < len(traj.t) - 1:
            sim.step(sim.dt)
    got = {k: np.array([r[k] for r in rows]) for k in ("drum_speed_true", "tub_x", "motor_torque_true")}
    for key, want in (("drum_speed_true", traj.spin), ("tub_x", traj.x), ("motor_torque_true", traj.drive_torque)):
        assert np.max(np.abs(got[key] - want)) < TOL, key
    assert np.max(np.abs(traj.drive_torque)) == pytest.approx(15.0)  # the limit binds on the ramp


def test_the_fmu_carries_its_model_files(tmp_path):
    """Includes and meshes travel inside the FMU: read back from its resources, with the source gone,
    the model is the same text and files, with the same design, machine and run options."""
    shutil.copytree(ROOT / "tests" / "data" / "mjcf", tmp_path / "mjcf")
    for name in ("include.xml", "meshdir.xml"):
        twin = load_model(tmp_path / "mjcf" / name)
        build_fmu(twin, tmp_path / f"{name}.fmu")
        with zipfile.ZipFile(tmp_path / f"{name}.fmu") as z:
            z.extractall(tmp_path / name)
        shutil.rmtree(tmp_path / "mjcf")
        config, carried = read_config(tmp_path / name / "resources")
        assert carried.xml == twin.xml and carried.files.includes == twin.files.includes
        assert carried.files.assets == twin.files.assets and (twin.files.includes or twin.files.assets)
        assert runs_of(config, carried) == (twin.design, twin.machine, SimOptions())
        shutil.copytree(ROOT / "tests" / "data" / "mjcf", tmp_path / "mjcf")


def test_cosim_outputs_on_a_cabinet_on_its_feet_are_twins(tmp_path):
    """washer3d_floor, read after each new command (a master that sets, reads, then steps): every 3D and
    feet output equals the trajectory's series and metrics' definitions, the command's reaction included."""
    twin = load_model("washer3d_floor")
    machine = default_machine(twin, None)
    profile = SpinProfile(duration_s=0.1)
    traj = simulate(twin, twin.design, machine, profile, SimOptions())[0]
    sim = CoSim(twin, twin.design, machine)
    rows = []
    speed, rate = profile_commands(profile, traj.t, sim.dt)
    for k in range(len(traj.t)):
        sim.set_inputs(float(speed[k]), float(rate[k]))
        rows.append(dict(sim.outputs()))
        if k < len(traj.t) - 1:
            sim.step(sim.dt)
    got = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    rv = rotation_vectors(tub_in_cabinet(traj.extra["tub_quat"], traj.extra["cabinet_quat"]))
    crit = margins(traj.extra["feet_xy_m"], traj.extra["cabinet_load_N"], traj.extra["cabinet_load_Nm"],
                   machine.friction)
    cab = traj.extra["cabinet_pos"]
    want = {"tub_x": traj.x, "tub_z": traj.z, "drum_speed_true": traj.spin, "f_hor": traj.f_hor, "f_ver": traj.f_ver,
            "tub_rock_x": rv[:, 0], "tub_roll_y": rv[:, 1], "tub_yaw_z": rv[:, 2],
            "translational_margin": crit["translational_margin_N"], "rotational_margin": crit["rotational_margin_Nm"],
            "lift_margin": crit["lift_margin_N"], "cabinet_slide": np.hypot(cab[:, 0] - cab[0, 0], cab[:, 1] - cab[0, 1])}
    errors = {k: float(np.max(np.abs(got[k] - v))) for k, v in want.items()}
    assert all(e < TOL for e in errors.values()), errors
    assert np.max(np.abs(got["lift_margin"] - crit["normal_N"].min(axis=1))) < TOL


def test_bad_inputs_are_refused_by_name():
    sim = CoSim(load_model("washer2d"))
    with pytest.raises(InputError, match="drum_speed_command must be a finite number"):
        sim.set_inputs(speed=float("nan"))
    with pytest.raises(InputError, match="has no controlled dampers"):
        sim.set_inputs(damper=0.5)
    with pytest.raises(InputError, match=r"communication step 0\.003 s is not a whole multiple of the model's "
                                         r"timestep 0\.005 s"):
        sim.step(0.003)


@pytest.mark.parametrize("at, step, says", [
    (0.01, 0.003, "twin: communication step 0.003 s is not a whole multiple of the model's timestep 0.005 s "
                  "(give it as n x 0.005 s)"),
    (0.0, 0.005, "twin: doStep from t = 0 s, but the FMU stands at t = 0.01 s: it steps on from where it is "
                 "(it cannot go back or skip ahead)"),
])
def test_the_fmu_refuses_a_step_it_cannot_make(run, capfd, at, step, says):
    """doStep fails and the FMU's log says why in one line (fmpy's default logger prints it)."""
    built = run[5]
    fmu, _ = _instance(built)
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.doStep(0.0, 2 * built.timestep_s)
        with pytest.raises(Exception, match="fmi2DoStep failed"):
            fmu.doStep(at, step)
    finally:
        fmu.freeInstance()
    assert [line for line in capfd.readouterr().out.splitlines() if "twin:" in line] == [f"[ERROR] {says}"]


def test_an_fmu_run_without_twin_says_so_in_one_line(run, capfd, monkeypatch):
    """The Python running the FMU cannot import twin: instantiating it fails, and its log says what to install."""
    built = run[5]
    monkeypatch.setitem(sys.modules, "twin.studies.fmu_slave", None)  # as if twin were not installed
    monkeypatch.delitem(sys.modules, built.identifier, raising=False)  # the FMU's script, imported afresh
    fmu, _ = _instance(built, instantiate=False)
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate(loggingOn=True)
    out = capfd.readouterr().out
    assert "this FMU runs the Python package twin" in out and "install twin in the Python that runs the FMU" in out


def _instance(built, instantiate: bool = True):
    unzipped = fmpy.extract(str(built.path))
    md = fmpy.read_model_description(unzipped)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="test")
    if instantiate:
        fmu.instantiate(loggingOn=True)
    return fmu, unzipped


@pytest.mark.parametrize("argv, says", [
    (["--out", "twin.txt"], "--out 'twin.txt' must be a .fmu file"),
    (["--model", "no_such_model", "--out", "twin.fmu"], "model file 'no_such_model' not found"),
    (["--set", "k=-5", "--out", "twin.fmu"], "design k = -5"),
    (["--dt", "0", "--out", "twin.fmu"], "--dt must be > 0 s"),
])
def test_twin_fmu_refuses_bad_input_in_one_line(tmp_path, monkeypatch, capsys, argv, says):
    monkeypatch.chdir(tmp_path)
    assert main(["fmu", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("twin fmu: error: ") and says in err and "\n" not in err
    assert not (tmp_path / "twin.fmu").exists()


def test_the_damper_command_drives_the_controlled_dampers_as_twins_schedule_does():
    """washer2d_semiactive given its schedule's command of each step as damper_command: twin's run."""
    from twin.sim.control import commands

    twin = load_model("washer2d_semiactive")
    machine = default_machine(twin, None)
    profile = SpinProfile(duration_s=0.6)  # the schedule switches on at 40 rpm and off at 250 rpm in it
    traj = simulate(twin, twin.design, machine, profile, SimOptions())[0]
    sim = CoSim(twin, twin.design, machine)
    damper = next(iter(commands(sim.model, twin.contract.control, profile, len(traj.t), sim.dt).values()))
    assert 0 < damper.mean() < 1
    speed, rate = profile_commands(profile, traj.t, sim.dt)
    x = []
    for k in range(len(traj.t)):
        sim.set_inputs(float(speed[k]), float(rate[k]), float(damper[k]))
        x.append(sim.outputs()["tub_x"])
        if k < len(traj.t) - 1:
            sim.step(sim.dt)
    assert np.max(np.abs(np.array(x) - traj.x)) < TOL
    with pytest.raises(InputError, match=r"damper_command must lie in \[0, 1\]"):
        sim.set_inputs(damper=1.5)


def test_a_damaged_fmu_configuration_is_refused_by_name(run, tmp_path):
    built = run[5]
    with zipfile.ZipFile(built.path) as z:
        z.extractall(tmp_path)
    config = tmp_path / "resources" / "twin_fmu.json"
    text = config.read_text()
    config.write_text(text.replace('"design"', '"designs"'))
    with pytest.raises(TwinError, match="twin_fmu.json: the file holds .*'designs'.* rebuild the FMU"):
        read_config(tmp_path / "resources")
    config.write_text("{not json")
    with pytest.raises(TwinError, match="twin_fmu.json cannot be read"):
        read_config(tmp_path / "resources")
