"""The drive's speed loop as a machine option (speed_kp_Nms, speed_ki_Nm; twin.model.drive_loop): its
values through machine JSON, --set and the exported XML, its bad values and XML refused by name, and
the torque-ripple fit's inertia correction on a record whose speed ripples. The PI loop's dynamics
against an independent solution are tests/test_unbalance.py's (reference_drive, solve_ivp)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from twin import Machine, SpinProfile, load_model, simulate
from twin.cli import main
from twin.core.errors import InputError, ModelError
from twin.measurement import torque_ripple as tr
from twin.model.twin_model import TwinModel, default_machine

PI = dict(speed_kp_Nms=13.0, speed_ki_Nm=240.0, motor_torque_limit_Nm=20.0)
SHORT = SpinProfile(duration_s=1.0)


@pytest.fixture(scope="module")
def twin():
    return load_model("washer2d")


def test_the_gains_round_trip_through_machine_json_set_and_the_exported_xml(twin, tmp_path):
    """as_dict leaves the defaults out and writes the gains where set; Machine.load reads them back; --set
    kp= ki= (the aliases) gives the same machine; an exported PI machine reads back its integral gain (its
    P gain is then the XML's own servo: 0) and runs the same trajectory bit for bit."""
    base = default_machine(twin)
    assert "speed_kp_Nms" not in base.as_dict() and "speed_ki_Nm" not in base.as_dict()
    pi = base.replace(**PI)
    path = tmp_path / "pi.json"
    path.write_text(json.dumps(pi.as_dict()))
    assert Machine.load(path) == pi
    assert base.replace(kp=13.0, ki=240.0, torque=20.0) == pi
    out = tmp_path / "r.json"
    assert main(["simulate", "--set", "kp=13", "--set", "ki=240", "--set", "torque=20", "--duration", "1",
                 "--transient", "0:1", "--steady", "0.5:1",
                 "--json", str(out)]) == 0
    written = json.loads(out.read_text())["machine"]
    assert (written["speed_kp_Nms"], written["speed_ki_Nm"], written["motor_torque_limit_Nm"]) == (13.0, 240.0, 20.0)
    again = TwinModel(twin.export_xml(twin.design, pi), "exported")
    assert (again.machine.speed_kp_Nms, again.machine.speed_ki_Nm, again.machine.motor_torque_limit_Nm) == (0.0, 240.0,
                                                                                                         20.0)
    a, b = simulate(twin, twin.design, pi, SHORT)[0], simulate(again, again.design, again.machine, SHORT)[0]
    np.testing.assert_array_equal(a.spin, b.spin)
    np.testing.assert_array_equal(a.drive_torque, b.drive_torque)
    plain = simulate(twin, twin.design, base, SHORT)[0]
    assert np.abs(plain.spin - a.spin).max() > 0.02  # the loop acts: another drum than the stiff servo (0.050 rad/s)


@pytest.mark.parametrize("argv, text", [
    (["--set", "ki=-1"], "speed_ki_Nm must be >= 0"),
    (["--set", "kp=-2"], "speed_kp_Nms must be >= 0"),
    (["--set", "ki=nan"], "--set ki must be finite"),
])
def test_bad_gains_are_one_line_and_status_2(argv, text, capsys):
    assert main(["simulate", *argv]) == 2
    err = capsys.readouterr().err
    assert text in err and len(err.strip().splitlines()) == 1


def test_an_xml_that_takes_twins_names_for_its_own_drive_is_refused_by_name(twin):
    """An actuator named as twin's integral term that is not one (a ctrlrange here), and a drum hinge that
    clamps its actuators' sum itself (twin writes that clamp from the machine's torque limit)."""
    xml = twin.export_xml(twin.design, default_machine(twin).replace(speed_ki_Nm=240.0))
    with pytest.raises(ModelError, match="'twin_spin_integral' is the name of twin's integral term"):
        TwinModel(xml.replace('name="twin_spin_integral"', 'name="twin_spin_integral" ctrlrange="-1 1" '
                                                            'ctrllimited="true"'), "bad")
    plain = twin.export_xml(twin.design, default_machine(twin))
    clamped = plain.replace('name="drum_spin"', 'name="drum_spin" actuatorfrcrange="-5 5" actuatorfrclimited="true"', 1)
    assert clamped != plain
    with pytest.raises(ModelError, match="clamps its actuators' torque"):
        TwinModel(clamped, "clamped")


def test_machines_with_and_without_integral_action_in_one_run_are_refused(twin):
    with pytest.raises(InputError, match="all have, or all lack, integral action"):
        simulate(twin, twin.design, [default_machine(twin), default_machine(twin).replace(**PI)], SHORT)


def test_the_ripple_fit_takes_the_inertias_share_out_of_a_rippling_speed():
    """A plateau at 90 rpm whose speed ripples once per turn (+-2 rpm, a soft loop) under a load of
    W cos(psi) (W = m g r, 0.8 kg at 0.25 m): each torque reading the mean over its period of the load and
    J w' (J 0.35 kg m^2). The torque's own ripple is not W (J w' is 35 % of it here, out of phase: the bare
    fit reads 18.6 % low); with the speed and J the fit reads W within 0.1 % (measured 0.009 %), the speed
    ripple and J w' within 1 % (0.02 %)."""
    fs, w0, J, W, ripple_rpm, phase = 200.0, 90 * 2 * math.pi / 60, 0.35, 0.8 * 9.81 * 0.25, 2.0, 0.7
    a = ripple_rpm * 2 * math.pi / 60

    def angle(t):  # the drum's angle with w = w0 + a cos(w0 t + phase)
        return w0 * t + a / w0 * (np.sin(w0 * t + phase) - math.sin(phase))

    t = np.arange(0, 6.0, 1 / fs)
    speed = w0 + a * np.cos(w0 * t + phase)
    fine = t[:, None] - np.linspace(1 / fs, 0, 65)[None, :]  # each reading's period, finely
    load = np.trapezoid(W * np.cos(angle(fine)), dx=1 / fs / 64, axis=1) * fs
    torque = 1.5 + load + J * np.concatenate(([0.0], np.diff(speed) * fs))
    psi = angle(t)
    window = tr.Window((t > 0.5) & (t < 5.5), 0.5, 5.5)
    rpm = speed * 60 / (2 * math.pi)
    bare = tr.fit_ripple(t, torque, psi, window)
    fit = tr.fit_ripple(t, torque, psi, window, rpm, J)
    assert abs(bare.amplitude_Nm / W - 1) > 0.05  # J w' left in
    assert fit.amplitude_Nm == pytest.approx(W, rel=1e-3)
    assert fit.speed_ripple_rpm == pytest.approx(ripple_rpm, rel=0.01)
    assert fit.inertia_Nm == pytest.approx(J * a * w0, rel=0.01) and fit.inertia_kg_m2 == J
