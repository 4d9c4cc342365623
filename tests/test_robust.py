"""Robust design: the plateau profile and profile genes, spin-up time, the motor torque limit, load sets."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from twin import Design, Machine, SpinProfile, SimOptions, Windows, compute_metrics, evaluate, load_model, simulate
from twin.design import PRESETS
from twin.errors import InputError
from twin.profiles import RPM

T = np.linspace(-0.1, 12.0, 4001)


# -- the spin profile -----------------------------------------------------------------------------------------
def test_a_plain_ramp_written_with_plateau_variables_is_todays_ramp_bit_for_bit():
    todays = 900 * RPM * -np.expm1(-np.maximum(T, 0.0) / 1.8)  # PAPER.md eq. 3 as profiles.py computes it
    todays_rate = 900 * RPM / 1.8 * np.exp(-np.maximum(T, 0.0) / 1.8)
    for p in (SpinProfile(rpm=900, tau_s=1.8), SpinProfile(rpm=900, tau_s=1.8, plateau_rpm=300, plateau_s=0.0)):
        assert np.array_equal(p.omega(T), todays) and np.array_equal(p.domega(T), todays_rate)
    up = SpinProfile(kind="updown", rpm=900, duration_s=20)
    assert np.array_equal(up.omega(T), up.replace(plateau_rpm=500, plateau_s=0.0).omega(T))


def test_the_plateau_holds_then_ramps_on_with_a_continuous_command_and_its_exact_derivative():
    p = SpinProfile(rpm=1200, tau_s=0.8, plateau_rpm=400, plateau_s=5.0)
    t = np.linspace(0, 12, 240001)
    w = p.omega(t)
    assert abs(w[t.searchsorted(4.99)] / RPM - 400) < 1.0  # held at the plateau before the switch
    assert abs(w[-1] / RPM - 1200) < 0.5 and np.all(np.diff(w) >= 0)
    assert np.max(np.abs(np.diff(w))) < 1e-3 * 1200 * RPM  # no jump at the switch
    mid = 0.5 * (t[1:] + t[:-1])
    assert np.allclose(np.diff(w) / np.diff(t), p.domega(mid), rtol=1e-4, atol=1e-3)
    same = SpinProfile(rpm=900, tau_s=1.8, plateau_rpm=900, plateau_s=4.0)  # a plateau at the top is the ramp
    assert np.allclose(same.omega(T), SpinProfile(rpm=900, tau_s=1.8).omega(T), rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("kw, text", [
    ({"plateau_rpm": 1000.0, "plateau_s": 2.0}, "plateau_rpm must lie in [0, rpm = 900]"),
    ({"plateau_rpm": 300.0, "plateau_s": 12.0}, "plateau_s must lie in [0, 12)"),
    ({"plateau_s": 2.0}, "needs a plateau speed"),
])
def test_bad_plateaus_are_refused(kw, text):
    with pytest.raises(InputError, match=text.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")):
        SpinProfile(rpm=900, **kw)


# -- spin-up time and the motor torque limit -------------------------------------------------------------------
@pytest.fixture(scope="module")
def twin2d():
    return load_model()


def test_spin_up_time_is_when_the_command_and_the_drum_reach_95_percent(twin2d):
    m = compute_metrics(simulate(twin2d, twin2d.design, twin2d.machine, SpinProfile(rpm=900, tau_s=1.8))[0])
    assert m.spin_up_command_s == pytest.approx(1.8 * math.log(20), abs=1e-5)  # 1 - exp(-t/tau) = 0.95
    assert m.spin_up_command_s <= m.spin_up_s < m.spin_up_command_s + 0.05
    plateau = compute_metrics(simulate(twin2d, twin2d.design, twin2d.machine,
                                       SpinProfile(rpm=900, tau_s=1.0, plateau_rpm=300, plateau_s=3.0))[0])
    assert plateau.spin_up_command_s == pytest.approx(3.0 + math.log((900 - 300 * (1 - math.exp(-3))) / 45),
                                                      abs=1e-5)


def test_a_profile_the_motor_cannot_follow_is_reported_not_tracked(twin2d):
    """The paper's ramp needs I N / tau = 18 N m at the start; the limit becomes the actuator's forcerange."""
    free, strong, weak = (twin2d.machine.replace(**kw) for kw in ({}, {"motor_torque_limit_Nm": 1e6},
                                                                   {"motor_torque_limit_Nm": 12.0}))
    runs = simulate(twin2d, twin2d.design, [free, strong, weak], SpinProfile())
    assert runs[0].ok and runs[1].ok and np.array_equal(runs[0].x, runs[1].x)  # a limit never reached changes nothing
    assert runs[2].status == "speed_not_reached" and "torque limit is 12 N m" in runs[2].message
    model = twin2d.compile(twin2d.design, weak)
    assert model.actuator_forcelimited[0] and list(model.actuator_forcerange[0]) == [-12.0, 12.0]
    slow = SpinProfile(tau_s=3.0)  # I N / tau = 10.8 N m: within the limit
    assert simulate(twin2d, twin2d.design, weak, slow)[0].ok


def test_the_torque_limit_round_trips_through_the_xml_and_bad_limits_are_refused(twin2d, tmp_path):
    from twin.model import TwinModel

    weak = twin2d.machine.replace(motor_torque_limit_Nm=12.345678901234)
    again = TwinModel(twin2d.export_xml(twin2d.design, weak), "exported")
    assert again.machine.motor_torque_limit_Nm == weak.motor_torque_limit_Nm
    assert twin2d.machine.motor_torque_limit_Nm == math.inf and "motor_torque_limit_Nm" not in twin2d.machine.as_dict()
    for bad in (0.0, -3.0):
        with pytest.raises(InputError, match="motor_torque_limit_Nm must be > 0"):
            Machine(motor_torque_limit_Nm=bad)
    p = subprocess.run([sys.executable, "-m", "twin", "simulate", "--set", "motor_torque_limit_Nm=0"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "motor_torque_limit_Nm must be > 0" in p.stderr and len(p.stderr.splitlines()) == 1
