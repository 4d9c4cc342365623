"""Modes: MuJoCo's linearisation against closed forms, and the predicted resonances against the
envelope peaks of a slow spin sweep."""

import json
import math

import numpy as np
import pytest

from twin.studies import modes as md
from twin.cli import main
from twin.core.design import Design, preset
from twin.core.machine import Machine
from twin.model.twin_model import GRAVITY

VERTICAL = Design(k=6000.0, c=300.0, xs=0.0, zs=0.2, xd=0.0, zd=0.2)  # no inclination


@pytest.mark.parametrize("gravity", [False, True])
def test_linearisation_matches_the_hand_derived_matrices(twin_model, gravity):
    machine = Machine(group_mass_kg=35.0, unbalance_mass_kg=0.7)
    got = md.tub_matrices(twin_model, preset("paper"), machine, gravity)
    want = md.closed_form_matrices(preset("paper"), machine, gravity)
    # Central differences of exact tendon forces at 1e-6 m: round-off ~1e-9 relative.
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, rtol=1e-6, atol=1e-6)


def test_vertical_springs_without_preload(twin_model):
    """w_z = sqrt(2k/m), zeta_z = 2c / (2 sqrt(2k m)); no preload: nothing restores x (rigid mode)."""
    m = Machine(group_mass_kg=40.0)
    modal = md.modes(twin_model, VERTICAL, m, gravity=False)
    rigid, vert = modal.modes
    assert rigid.natural_hz == 0.0 and rigid.axis == "x" and math.isnan(rigid.damping_ratio)
    wz = math.sqrt(2 * VERTICAL.k / m.group_mass_kg)
    assert vert.axis == "z" and vert.natural_hz == pytest.approx(wz / (2 * math.pi), rel=1e-6)
    assert vert.damping_ratio == pytest.approx(VERTICAL.c / math.sqrt(2 * VERTICAL.k * m.group_mass_kg), rel=1e-6)
    assert vert.critical_rpm == pytest.approx(60 * wz / (2 * math.pi), rel=1e-6)
    assert vert.shape == pytest.approx((0.0, 1.0), abs=1e-9)


def test_vertical_springs_with_preload_are_a_pendulum(twin_model):
    """Under gravity each spring carries m g / 2: geometric stiffness 2 T / zs = m g / zs in x, so
    w_x = sqrt(g / zs) whatever the mass, undamped (vertical dampers); z is unchanged."""
    m = Machine(group_mass_kg=35.0)
    x, z = md.modes(twin_model, VERTICAL, m, gravity=True).modes
    assert x.axis == "x" and x.natural_hz == pytest.approx(math.sqrt(GRAVITY / VERTICAL.zs) / (2 * math.pi), rel=1e-6)
    assert x.damping_ratio == pytest.approx(0.0, abs=1e-9)
    assert z.natural_hz == pytest.approx(math.sqrt(2 * VERTICAL.k / m.group_mass_kg) / (2 * math.pi), rel=1e-6)


def test_poles_agree_with_the_modal_frequencies(twin_model):
    modal = md.modes(twin_model, preset("paper"))
    assert modal.damping_coupling < 1e-9  # symmetric block: x and z decouple
    upper = sorted(p for p in modal.poles if p.imag > 0)
    for mode in modal.modes:
        wn, zeta = 2 * math.pi * mode.natural_hz, mode.damping_ratio
        assert min(abs(p - complex(-zeta * wn, wn * math.sqrt(1 - zeta**2))) for p in upper) < 1e-6 * wn


def test_slow_sweep_resonance_is_at_the_predicted_peak_speed(twin_model):
    """Cross-check against the simulation: 240 s sweeps up and down to 400 rpm.

    Up and down peaks lag by about +-5 % for the light x mode (zeta 0.14) and their mean keeps
    ~1.5 % (sweep rate to second order and the 16 mm resonant amplitude's geometric stiffening;
    0.1 % with a tenth of the unbalance at 480 s). 3 % is twice that, and still fails for a 6 %
    error in stiffness or mass.
    """
    modal = md.modes(twin_model, preset("paper"))
    peaks = md.sweep_resonances(twin_model, preset("paper"), top_rpm=400.0, sweep_s=240.0)
    for mode in modal.modes:
        p = peaks[mode.axis]
        if mode.axis == "x":  # the light mode: the run-up peaks late, the run-down early
            assert p.up_rpm > mode.peak_rpm > p.down_rpm
        assert p.rpm == pytest.approx(mode.peak_rpm, rel=0.03), mode.axis


def test_cli_modes_json(tmp_path, capsys):
    j = tmp_path / "m.json"
    assert main(["modes", "--design", "paper", "--machine", "model", "--json", str(j)]) == 0
    out = capsys.readouterr().out
    assert "critical rpm" in out and "1 (x)" in out
    r = json.loads(j.read_text())
    assert [m["axis"] for m in r["modes"]] == ["x", "z"]
    assert r["modes"][0]["critical_rpm"] == pytest.approx(61.5, abs=0.1)  # sqrt(1659.5 / 40) rad/s


@pytest.mark.parametrize("argv, text", [
    (["--set", "xs=0", "--set", "xd=0", "--sweep"], "has a rigid mode"),
    (["--sweep", "--sweep-rpm", "100"], "must be at least 1.5x the highest peak speed"),
    (["--sweep", "--sweep-s", "-1"], "--sweep-s must be > 0 s"),
    (["--set", "group_mass_kg=-3"], "group_mass_kg must be > 0"),
])
def test_bad_input_is_one_line_exit_2(capsys, argv, text):
    assert main(["modes", *argv]) == 2
    err = capsys.readouterr().err
    assert text in err and err.count("\n") == 1
