"""washer3d_floor (the whole machine in 3D on its feet), the 3D stepping criteria and the tub's tilt."""

import math

import mujoco
import numpy as np
import pytest

from twin import SimOptions, SpinProfile, Windows, evaluate, load_model, simulate
from twin.core import criteria
from twin.core.errors import ModelError
from twin.model.contract import body_sensors, touch_sensor
from twin.model.twin_model import TwinModel, models_dir
from twin.sim import forces
from twin.sim.simulation import spin_control

SHORT = SpinProfile(rpm=1400, tau_s=0.8, duration_s=5.0)  # the run-up and 2 s at speed: seconds to run
SHORT_WINDOWS = Windows(transient=(0.0, 2.5), steady=(4.0, 5.0))
STILL = SpinProfile(rpm=0.0, duration_s=1.0)
STILL_WINDOWS = Windows(transient=(0.0, 0.5), steady=(0.5, 1.0))


@pytest.fixture(scope="module")
def floor3d():
    return load_model("washer3d_floor")


def test_the_whole_machine_holds_with_a_light_load_and_walks_and_turns_with_a_heavy_front_one(floor3d):
    light, heavy = evaluate(floor3d, [floor3d.design], [floor3d.machine.replace(unbalance_mass_kg=0.5),
                                                        floor3d.machine.replace(unbalance_mass_kg=2.0,
                                                                                unbalance_offset_m=-0.15)],
                            SHORT, SHORT_WINDOWS, SimOptions(timestep_s=0.0025, check_step="never"))
    assert light.status == heavy.status == "ok"
    e = light.extra
    assert not (e["walked"] or e["turned"] or e["lifted"]) and e["cabinet_yaw_deg"] < 0.01
    assert light.stepping_ok and min(e[k] for k in criteria.KEYS) > 0 and e["criterion_agrees"]
    e = heavy.extra
    assert e["walked"] and e["turned"] and e["lifted"] and e["cabinet_yaw_deg"] > 0.5
    assert not heavy.stepping_ok and e["lift_margin_N"] < 0 and e["criterion_agrees"]
    assert min(e[f"foot{i}_min_normal_N"] for i in range(1, 5)) == 0.0  # a foot left the floor


def test_margins_against_a_hand_calculation():
    """Feet wider at the front than at the rear, a vertical load W with a tipping moment M_x and a yaw
    moment M_z: by symmetry the front feet carry W/4 - M_x each (sum N y = -M_x with y = +-0.25 m)
    and the rear ones W/4 + M_x."""
    from twin.core.metrics import CRITERIA_KEYS

    assert CRITERIA_KEYS == criteria.KEYS
    feet = np.array([[0.3, 0.25], [-0.3, 0.25], [0.2, -0.25], [-0.2, -0.25]])
    w, mx, mz, fx, fy, mu = 700.0, 50.0, 20.0, 30.0, 40.0, 0.2
    got = criteria.margins(feet, np.array([[fx, fy, -w]]), np.array([[mx, 0.0, mz]]), mu)
    front, rear = w / 4 - mx, w / 4 + mx
    arm_front, arm_rear = math.hypot(0.3, 0.25), math.hypot(0.2, 0.25)
    np.testing.assert_allclose(got["normal_N"][0], [front, front, rear, rear], rtol=1e-12)
    assert got["translational_margin_N"][0] == pytest.approx(mu * w - math.hypot(fx, fy), rel=1e-12)
    assert got["rotational_margin_Nm"][0] == pytest.approx(mu * 2 * (front * arm_front + rear * arm_rear) - mz, rel=1e-12)
    assert got["lift_margin_N"][0] == pytest.approx(front, rel=1e-12)


def test_rotational_margin_of_a_still_machine_is_the_hand_calculation(floor3d):
    """Drum still, 3 kg of laundry hanging at the bottom of the drum at its rear: the machine's weight
    W = M g on four feet at (+-0.32, +-0.26) m. Hand: every foot is at r = sqrt(0.32^2 + 0.26^2), so
    the feet resist a yaw moment of fc W r; they share W as a rigid cabinet on equal feet does,
    N = W/4 + W ybar y / (4 0.26^2), the centre of mass moved back by ybar = m_u 0.15 m / M. What is
    left of the settle (forces of up to 0.03 N, measured, on a 687 N machine) moves the margins, so
    they are held to 0.05 N (N m). MuJoCo's soft contacts share the weight the same way (its touch
    sensors, to the same 0.05 N)."""
    m = floor3d.machine.replace(unbalance_mass_kg=3.0, unbalance_offset_m=0.15, unbalance_angle_rad=-math.pi / 2)
    tr = simulate(floor3d, [floor3d.design], [m], STILL)[0]
    got = evaluate(floor3d, [floor3d.design], [m], STILL, STILL_WINDOWS)[0]
    w = m.machine_mass_kg * 9.81
    r = math.hypot(0.32, 0.26)
    ybar = m.unbalance_mass_kg * 0.15 / m.machine_mass_kg
    hand = [w / 4 + w * ybar * y / (4 * 0.26**2) for y in (-0.26, -0.26, 0.26, 0.26)]
    assert got.extra["rotational_margin_Nm"] == pytest.approx(m.friction * w * r, abs=0.05)
    assert got.extra["translational_margin_N"] == pytest.approx(m.friction * w, abs=0.05)
    assert got.extra["lift_margin_N"] == pytest.approx(min(hand), abs=0.05)
    touch = [tr.extra[touch_sensor(f"foot{i}")][-1] for i in range(1, 5)]
    np.testing.assert_allclose(touch, hand, atol=0.05)


def _cabinet_dofs(model, twin):
    j = next(j for j in range(model.njnt) if model.jnt_bodyid[j] == model.body(twin.contract.cabinet).id)
    return int(model.jnt_dofadr[j])


def test_the_group_wrench_is_what_mujoco_applies_to_the_cabinet(floor3d):
    """Identity: the force and moment the criteria take from the group's momentum (sum m a, sum
    (x - P) x m a + dL/dt) are the generalised force MuJoCo's suspension applies to the cabinet's free
    joint (qfrc_passive on its six DOFs: the tendons are the only coupling); with MuJoCo's constraint
    forces on the cabinet (the feet's contacts) they close its equation of motion; and the touch
    sensors read the contacts' normal forces."""
    machine = floor3d.machine.replace(unbalance_mass_kg=1.5, unbalance_offset_m=-0.15)
    model = floor3d.compile(floor3d.design, machine)
    # the constraint solver to round-off (its default tolerance leaves 5e-5 of the contact forces)
    model.opt.tolerance, model.opt.iterations = 0.0, 1000
    data = mujoco.MjData(model)
    profile = SpinProfile(rpm=900, tau_s=0.3, duration_s=1.0)
    dt = model.opt.timestep
    u = spin_control(model, profile, (np.arange(int(1.0 / dt)) + 0.5) * dt)
    get = forces.Slices(model)
    c = _cabinet_dofs(model, floor3d)
    cab = model.body(floor3d.contract.cabinet).id
    checked = 0
    for k, ctrl in enumerate(u):
        data.ctrl[0] = ctrl
        mujoco.mj_step(model, data)
        if k % 10 or k < 50:
            continue
        mujoco.mj_forward(model, data)
        sens = data.sensordata[None, None, :].copy()
        origin = data.xpos[cab].copy()
        f, mo = forces.group_wrench([model], sens, get, floor3d.contract.group_bodies, origin[None, None, :])
        rot = data.xmat[cab].reshape(3, 3)
        scale = np.abs(data.qfrc_passive[c:c + 6]).max()
        np.testing.assert_allclose(f[0, 0], data.qfrc_passive[c:c + 3], atol=1e-9 * scale)
        np.testing.assert_allclose(mo[0, 0], rot @ data.qfrc_passive[c + 3:c + 6], atol=1e-9 * scale)
        # the cabinet's equation of motion, MuJoCo's own terms, with our wrench for the suspension's:
        # M qacc + bias = (group wrench) + qfrc_constraint (the feet's contact forces)
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        generalised = np.concatenate([f[0, 0], rot.T @ mo[0, 0]])
        inertia = full[c:c + 6] @ data.qacc + data.qfrc_bias[c:c + 6]
        np.testing.assert_allclose(inertia, generalised + data.qfrc_constraint[c:c + 6], atol=1e-9 * scale)
        normals = {f"foot{i}": 0.0 for i in range(1, 5)}
        for i in range(data.ncon):
            con = data.contact[i]
            out = np.zeros(6)
            mujoco.mj_contactForce(model, data, i, out)
            normals[model.geom(con.geom2 if model.geom_bodyid[con.geom2] == cab else con.geom1).name] += out[0]
        for foot, n in normals.items():
            assert data.sensor(touch_sensor(foot)).data[0] == pytest.approx(n, rel=1e-9, abs=1e-9)
        checked += 1
    assert checked >= 10


def test_the_tilt_is_a_design_variable_that_turns_the_tub_and_keeps_every_element_vector(floor3d):
    assert "tilt" in floor3d.variable_names and floor3d.design.tilt == 0.0
    tilted = floor3d.design.replace(tilt=0.15)
    model = floor3d.compile(tilted)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    axis = data.xmat[model.body("drum").id].reshape(3, 3)[:, 1]
    assert math.degrees(math.acos(abs(axis[1]))) == pytest.approx(math.degrees(0.15), rel=1e-9)
    drawn = floor3d.geometry.vectors()
    for e in floor3d.contract.elements:
        np.testing.assert_allclose(data.site(e.cabinet_site).xpos - data.site(e.tub_site).xpos, drawn[e.name], atol=1e-12)
    again = TwinModel(floor3d.export_xml(tilted), "exported.xml")
    assert again.design == tilted
    # At rest the tilted tub stays where it is drawn: its springs carry the group's weight there with
    # the laundry on the drum axis (twin's equilibrium; hanging off the tilted axis it would pitch
    # the tub a little). In a fixed cabinet: on feet, the cabinet's own rocking on its soft contacts
    # after the settle moves it by microns.
    fixed = TwinModel((models_dir() / "washer3d_floor.xml").read_text().replace('<freejoint name="cabinet_free"/>', ""),
                      "fixed.xml")
    on_axis = fixed.machine.replace(unbalance_radius_m=1e-9)
    tr = simulate(fixed, [tilted], [on_axis], STILL)[0]
    assert np.abs(tr.x).max() < 1e-10 and np.abs(tr.z).max() < 1e-10  # measured 2e-12 m


def test_a_tilt_on_a_tub_that_slides_is_refused_by_name():
    xml = (models_dir() / "washer2d.xml").read_text()
    xml = xml.replace('<text name="twin:variables" data="k c xs zs xd zd"/>',
                      '<text name="twin:variables" data="k c xs zs xd zd tilt"/><text name="twin:var:tilt" data="tub.tilt"/>')
    with pytest.raises(ModelError, match="tilt turns a tub on a free joint"):
        TwinModel(xml, "slides.xml")


def test_the_recording_shows_the_cabinet_from_above_its_feet_and_the_margins(floor3d, tmp_path):
    from twin.core.metrics import yaw_angles
    from twin.recording.reader import RecordingReader
    from twin.recording.simulation import record_simulation

    machine = floor3d.machine.replace(unbalance_mass_kg=2.0, unbalance_offset_m=-0.15)
    tr = simulate(floor3d, [floor3d.design], [machine], SHORT, SimOptions(timestep_s=0.0025, check_step="never"))[0]
    r = RecordingReader(record_simulation(tmp_path / "f.rrd", floor3d, tr, windows=SHORT_WINDOWS))
    assert {"/above/path", "/above/footprint", "/plots/cabinet/yaw", "/plots/cabinet/slide",
            *(f"/plots/feet/foot{i}" for i in range(1, 5)),
            *(f"/plots/criteria/{k}" for k in criteria.KEYS)} <= r.entities
    assert {"Cabinet from above [mm]", "Feet normal forces [N]", "3D criteria margins"} <= \
        {n.split(":")[0] for n in r.view_names()}  # a chart's name goes on with its colour key
    t, yaw = r.series("plots/cabinet/yaw")
    np.testing.assert_allclose(yaw, np.degrees(yaw_angles(tr.extra["cabinet_quat"])), rtol=1e-6, atol=1e-6)
    _, n1 = r.series("plots/feet/foot1")
    np.testing.assert_allclose(n1, tr.extra[touch_sensor("foot1")], rtol=1e-6, atol=1e-4)
    assert np.abs(yaw).max() > 0.5  # this load turns the cabinet
    report = r.text()  # the report names the 3D criteria, the one that failed the run, and what the feet did
    failed = report.split("**The stepping check fails on ")[1].split("**")[0].split(", ")
    assert "| lift_margin_N |" in report and {"stepping_margin_N", "lift_margin_N"} <= set(failed)
    assert "| walked | yes |" in report and "| turned | yes |" in report and "| stepping_ok | FAIL |" in report


def test_holding_the_cabinet_keeps_the_machine_and_its_criteria(floor3d):
    """hold_cabinet: the cabinet's free joint gone, nothing touching (no contact solver), the same
    design, machine and feet; its criteria are close to those of the cabinet on its feet while it
    stands still (a light load: within 5 %, measured 3.4 % on the translational margin: on its soft
    feet the free cabinet rocks a little, which changes the forces the group puts on it)."""
    from twin.model.twin_model import hold_cabinet
    from twin.sim import engine

    held = hold_cabinet(floor3d)
    assert not held.contract.cabinet_free and held.contract.feet == floor3d.contract.feet
    assert held.design == floor3d.design and held.machine == floor3d.machine
    assert engine.plan(held).kind == "plain" and hold_cabinet(held) is held
    m = floor3d.machine.replace(unbalance_mass_kg=0.5)
    options = SimOptions(timestep_s=0.0025, check_step="never")
    a = evaluate(held, [held.design], [m], SHORT, SHORT_WINDOWS, options)[0]
    b = evaluate(floor3d, [floor3d.design], [m], SHORT, SHORT_WINDOWS, options)[0]
    assert a.status == b.status == "ok" and not (b.extra["walked"] or b.extra["turned"])
    for k in criteria.KEYS:
        assert a.extra[k] == pytest.approx(b.extra[k], rel=5e-2), k
