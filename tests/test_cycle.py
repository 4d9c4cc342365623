"""The spin cycle's controller on the twin (twin.studies.policy, twin.studies.cycle, `twin cycle`):
the safe map's reading, the policies' decisions, the laundry's streams, a small population on
washer2d with the twin as the plant, and the command line with an envelope file."""

import json
import math

import numpy as np
import pytest

from twin.cli import main
from twin.core.errors import InputError
from twin.core.profiles import SpinProfile
from twin.measurement.drive import measurement_profile
from twin.model.twin_model import default_machine
from twin.studies.cycle import Plant, run_cycles
from twin.studies.policy import Laundry, Load, Policy, SafeMap, policy_space, stream

SAFE = SafeMap((0.5, 1.0, 1.5), (400.0, 800.0, 1200.0),
               np.array([[1, 1, 1],    # 0.5 kg: safe to 1200
                         [1, 1, 0],    # 1.0 kg: to 800
                         [1, 0, 0]]))  # 1.5 kg: to 400


def test_the_safe_map_is_read_outward_to_the_grid():
    assert SAFE.top_rpm(0.3, 0.5) == 1200  # below the grid: its first row
    assert SAFE.top_rpm(0.7, 0.7) == 800  # between 0.5 and 1.0: both rows
    assert SAFE.top_rpm(1.0, 1.0) == 800  # on a grid mass: that row alone
    assert SAFE.top_rpm(0.9, 1.2) == 400  # rows 0.5 to 1.5
    assert SAFE.top_rpm(1.0, 1.6) is None  # beyond the grid
    with pytest.raises(InputError, match="must increase strictly"):
        SafeMap((1.0, 0.5), (400.0,), np.ones((2, 1)))


def test_the_policies_decide_as_they_say():
    est = Policy(margin=0.1, k_sigma=2.0, min_rpm=800.0, tries=2)
    assert est.decide(SAFE, 0.4, 0.01, 2) == (1200.0, False)  # 0.4 * 1.1 + 0.02 = 0.46: the 0.5 row
    assert est.decide(SAFE, 0.45, 0.01, 2) == (800.0, False)  # 0.515: the 0.5 and 1.0 rows
    assert est.decide(SAFE, 0.85, 0.01, 2) == (800.0, False)  # 0.955: still the 0.5 and 1.0 rows
    assert est.decide(SAFE, 0.95, 0.01, 2) == (400.0, True)  # 1.065 kg reaches the 1.5 row: redistribute
    assert est.decide(SAFE, 0.95, 0.01, 0) == (400.0, False)  # no tries left: spin at the reduced speed
    assert est.decide(SAFE, 1.6, 0.01, 0) == (0.0, False)  # nothing safe: no spin
    assert Policy(kind="oracle", margin=0.5).decide(SAFE, 1.0, 0.3, 0) == (800.0, False)  # truth, no margin
    assert Policy(kind="fixed", fixed_rpm=1000).decide(None, 2.0, 0.0, 3) == (1000.0, False)
    space = policy_space(est)
    assert space.names == ("margin", "k_sigma", "min_rpm", "tries")
    design = space.base.replace(tries=2.6, margin=0.3)
    assert Policy.from_design(design, est) == est.replace(tries=3, margin=0.3)


def test_a_load_redistributes_into_the_same_laundry_under_every_policy():
    lau = Laundry(0.1, 2.0, 0.15)
    a, b = lau.draw(stream(4, 7, 2)), lau.draw(stream(4, 7, 2))
    assert a == b and lau.draw(stream(4, 7, 3)) != a
    assert all(0.1 <= ld.mass_kg <= 2.0 and abs(ld.offset_m) <= 0.15 for ld in lau.population(50, 1))


@pytest.fixture(scope="module")
def plant(twin_model):
    """washer2d on the rig machine, a short measurement and spin, a small bias table, a hand-made safe map."""
    return Plant(twin_model, machine=default_machine(twin_model), spin_profile=SpinProfile(duration_s=6.0),
                 measurement=measurement_profile(90.0, 6.0, 60.0, 1.5), table_masses_kg=(0.2, 0.6, 1.0, 1.4, 2.0),
                 safe=SafeMap((0.5, 1.0, 1.5, 2.0), (400.0, 800.0, 1200.0),
                              np.array([[1, 1, 1], [1, 1, 0], [1, 0, 0], [0, 0, 0]])))


def test_a_population_runs_through_the_twin(plant):
    loads = [Load(0.4, 1.0), Load(1.3, 4.0), Load(1.8, 2.5)]
    policy = Policy(margin=0.05, k_sigma=2.0, min_rpm=800.0, tries=1)
    lau = Laundry(0.1, 1.0)
    pop = run_cycles(plant, policy, loads, lau, seed=5)
    oracle = run_cycles(plant, policy.replace(kind="oracle"), loads, lau, seed=5)
    for c in pop.cycles:
        for m in c.measured:  # the drive's estimate of each load it measured (0.1 N m noise)
            assert m.estimate.unbalance_kg == pytest.approx(m.load.mass_kg, rel=0.03)
            assert m.estimate.inertia_kg_m2 == pytest.approx(0.3 + 1e-5 + m.load.mass_kg * 0.0625, rel=0.05)
    first, second, third = pop.cycles
    assert first.redistributions == 0 and first.top_rpm == 1200 and first.spin.problems == ()
    assert second.redistributions == 1 and third.redistributions == 1  # 1.3 and 1.8 kg: below 800 rpm
    assert second.final == lau.draw(stream(5, 1, 1)) == oracle.cycles[1].final  # the same laundry
    assert [c.top_rpm for c in pop.cycles] == [c.top_rpm for c in oracle.cycles]
    s = pop.summary()
    assert s["loads"] == 3 and s["redistributions"] == 2 and s["walked"] == 0
    assert s["mean_time_redistributing_s"] == pytest.approx(2 / 3 * (30 + plant.measurement.duration_s))
    fixed = run_cycles(plant, Policy(kind="fixed", fixed_rpm=1200.0), loads, lau)
    assert fixed.cycles[2].spin.walked  # 1.8 kg at 1200 rpm breaks the stepping criterion
    assert fixed.summary()["redistributions"] == 0


def test_twin_cycle_with_an_envelope_file(tmp_path, twin_model, capsys):
    machine = default_machine(twin_model)
    masses, rpms = (0.5, 1.0), (400.0, 1000.0)
    grid = [{"unbalance_kg": m, "rpm": r, "safe": bool(m < 1.0 or r < 1000)} for m in masses for r in rpms]
    env = tmp_path / "env.json"
    env.write_text(json.dumps({"unbalance_kg": masses, "rpm": rpms, "grid": grid, "design": twin_model.design.as_dict(),
                               "machine": machine.as_dict(), "profile": SpinProfile(duration_s=6.0).as_dict(),
                               "clearance_mm": 25.0}))
    out = tmp_path / "c.json"
    assert main(["cycle", "--unbalance", "0.7", "--angle", "30", "--envelope", str(env), "--json", str(out),
                 "--tries", "0", "--policy", "oracle"]) == 0
    text = capsys.readouterr().out
    assert "spin to 400 rpm" in text and "0 walked" in text
    got = json.loads(out.read_text())["policies"]["oracle"]
    assert got["cycles"][0]["top_rpm"] == 400 and math.isclose(got["cycles"][0]["load"]["mass_kg"], 0.7)
    env.write_text(json.dumps({**json.loads(env.read_text()), "design": {**twin_model.design.as_dict(), "k": 5000.0}}))
    assert main(["cycle", "--envelope", str(env)]) == 2
    assert "is of the design" in capsys.readouterr().err


def test_the_cycle_recording_holds_each_try_and_the_spin(plant, tmp_path):
    from twin.recording import RecordingReader
    from twin.recording.cycle import CYCLE_TIMELINE, record_cycle, record_unbalance

    cycle = run_cycles(plant, Policy(min_rpm=800.0, tries=1), [Load(1.3, 4.0)], Laundry(0.1, 1.0), seed=5).cycles[0]
    path = record_cycle(tmp_path / "cycle.rrd", cycle, plant)
    rd = RecordingReader(path)
    assert rd.time_panel_timeline == CYCLE_TIMELINE
    assert {"/drive/torque/try0/fit", "/drive/torque/try1/once_per_turn", "/estimate/unbalance", "/estimate/truth/try1",
            "/decision", "/spin/displacement", "/spin/margin", "/report"} <= rd.entities
    t, est = rd.series("/estimate/unbalance", CYCLE_TIMELINE)
    assert est.ravel() == pytest.approx([m.estimate.unbalance_kg for m in cycle.measured])
    t_fit, fit = rd.series("/drive/torque/try1/fit", CYCLE_TIMELINE)
    assert t_fit.min() > 30  # the second try after the first's 7.5 s and 30 s of tumbling
    one = record_unbalance(tmp_path / "one.rrd", cycle.measured[0].estimate)
    assert "/drive/torque/record/measured" in RecordingReader(one).entities
