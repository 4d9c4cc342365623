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
