"""The MJCF contract, design/machine editing and exact export."""

import math

import numpy as np
import pytest

from twin import Design, Machine, SpinProfile, evaluate, load_model, preset
from twin.core.errors import InputError, ModelError
from twin.model.twin_model import TwinModel, default_model_path


def test_shipped_model_reads_the_paper_design_and_default_machine(twin_model):
    assert twin_model.design == preset("paper")
    assert twin_model.machine == Machine()


def test_every_element_is_named():
    import mujoco
    m = mujoco.MjModel.from_xml_path(str(default_model_path()))
    for kind, n in (("body", m.nbody), ("joint", m.njnt), ("site", m.nsite), ("tendon", m.ntendon),
                    ("actuator", m.nu), ("sensor", m.nsensor)):
        for i in range(1 if kind == "body" else 0, n):
            assert getattr(m, kind)(i).name, f"unnamed {kind} {i}"


def test_design_writes_stiffness_damping_and_anchors(twin_model):
    d = Design(k=7000, c=200, xs=0.1, zs=0.15, xd=0.05, zd=0.12)
    m = twin_model.compile(d, Machine(group_mass_kg=45, unbalance_mass_kg=1.0, unbalance_radius_m=0.2,
                                      unbalance_angle_rad=0.5))
    import mujoco
    data = mujoco.MjData(m)
    mujoco.mj_kinematics(m, data)
    v = data.site("spring2_cabinet").xpos - data.site("spring2_tub").xpos
    np.testing.assert_allclose(v, [-0.1, 0, 0.15], atol=1e-12)
    v = data.site("damper1_cabinet").xpos - data.site("damper1_tub").xpos
    np.testing.assert_allclose(v, [0.05, 0, -0.12], atol=1e-12)
    assert m.tendon_stiffness[m.tendon("spring1").id] == 7000 and m.tendon_damping[m.tendon("damper2").id] == 200
    assert m.tendon_lengthspring[m.tendon("spring1").id][0] == pytest.approx(math.hypot(0.1, 0.15))
    assert m.body_subtreemass[m.body("tub").id] == pytest.approx(45)
    ub = m.body("unbalance")
    assert m.body_mass[ub.id] == 1.0
    np.testing.assert_allclose(m.body_pos[ub.id][[0, 2]], [0.2 * math.cos(0.5), 0.2 * math.sin(0.5)])


def test_exported_design_reloads_exactly_and_gives_identical_metrics(twin_model, tmp_path):
    d = Design(k=5000 + 3 * 2500 / 7, c=150 + 5 * 250 / 7, xs=0.03 + 3 * 0.0143, zs=0.09 + 6 * 0.0204,
               xd=0.03 + 4 * 0.0143, zd=0.10 + 2 * 0.01528)
    mach = Machine(group_mass_kg=41.3, unbalance_mass_kg=0.8123456789, unbalance_angle_rad=0.3)
    path = tmp_path / "best.xml"
    path.write_text(twin_model.export_xml(d, mach))
    again = load_model(path)
    assert again.design == d
    assert again.machine.unbalance_mass_kg == mach.unbalance_mass_kg
    assert again.machine.group_mass_kg == pytest.approx(mach.group_mass_kg, rel=1e-14)
    a = evaluate(twin_model, [d], mach)[0]
    b = evaluate(again, [again.design], again.machine)[0]
    assert a == b


def test_malformed_xml_is_one_line_error():
    with pytest.raises(ModelError, match="cannot parse MJCF"):
        TwinModel("<mujoco><worldbody><body></mujoco>", where="bad.xml")


def test_bad_values_are_refused(twin_model):
    with pytest.raises(InputError, match="design k = -1 makes spring1.stiffness negative"):
        twin_model.check_design(twin_model.design.replace(k=-1))
    with pytest.raises(InputError, match="design k must be a finite number"):
        Design(k=float("nan"))
    with pytest.raises(InputError, match="machine_mass_kg .* must exceed group_mass_kg"):
        Machine(machine_mass_kg=30.0)
    with pytest.raises(InputError, match="group_mass_kg"):
        Machine(group_mass_kg=0)
    with pytest.raises(InputError, match="unknown design preset"):
        preset("paper-f9")
    with pytest.raises(InputError, match="duration"):
        SpinProfile(duration_s=-1)


def test_profiles(tmp_path):
    up = SpinProfile(kind="updown", duration_s=20, down_at_s=12)
    w = up.omega([0, 11.99, 20]) / (2 * math.pi / 60)
    assert w[0] == 0 and w[1] == pytest.approx(900 * (1 - math.exp(-11.99 / 1.8))) and w[2] < 20
    csv = tmp_path / "p.csv"
    csv.write_text("t,rpm\n0,0\n2,600\n4,600\n")
    tab = SpinProfile.from_csv(csv)
    assert tab.duration_s == 4 and tab.omega(1.0) == pytest.approx(300 * 2 * math.pi / 60)
    assert tab.domega(3.0) == 0 and tab.domega(1.0) == pytest.approx(300 * 2 * math.pi / 60)
    (tmp_path / "bad.csv").write_text("time,speed\n0,0\n")
    with pytest.raises(InputError, match="lacks column"):
        SpinProfile.from_csv(tmp_path / "bad.csv")


def test_a_profile_csv_with_a_byte_order_mark_reads(tmp_path):
    # Excel's "CSV UTF-8" starts the file with a BOM; read as text it glued itself to the first column name.
    (tmp_path / "bom.csv").write_bytes("\ufefft,rpm\r\n0,0\r\n2,600\r\n4,600\r\n".encode("utf-8"))
    tab = SpinProfile.from_csv(tmp_path / "bom.csv")
    assert tab.times_s == (0.0, 2.0, 4.0) and tab.rpms == (0.0, 600.0, 600.0)


def test_a_table_profile_must_start_at_rest(tmp_path):
    (tmp_path / "p.csv").write_text("t,rpm\n0,900\n12,900\n")
    with pytest.raises(InputError, match="must start at 0 rpm"):
        SpinProfile.from_csv(tmp_path / "p.csv")


def test_a_run_without_motion_has_no_fitness(twin_model):
    m = evaluate(twin_model, [twin_model.design], profile=SpinProfile(rpm=0))[0]
    assert math.isnan(m.f1) and math.isnan(m.f3) and m.fitness("f1") == 0.0 and m.fitness("f3") == 0.0
