"""The 3D model (free tub, front/rear pairs) and the floor model (cabinet on feet) against the planar one."""

import numpy as np
import pytest

from twin import SimOptions, evaluate, load_model
from twin.model.twin_model import TwinModel, models_dir
from twin.studies.optimize import GASettings, optimize

KEYS = ("x_tr_max_mm", "x_tr_min_mm", "z_tr_max_mm", "z_tr_min_mm", "x_ss_amp_mm", "z_ss_amp_mm",
        "radial_max_mm", "f1", "f2", "f3")


@pytest.fixture(scope="module")
def washer3d():
    return load_model("washer3d")


@pytest.fixture(scope="module")
def floor():
    return load_model("washer2d_floor")


def test_3d_reduces_to_the_planar_model_when_the_tub_cannot_rotate(twin_model):
    """Middle-plane unbalance and a tub too heavy to rotate: only x and z are left, as in washer2d.

    Residual 0.025 % (measured): the motor's reaction torque still rolls the tub by ~0.02 deg.
    """
    xml = (models_dir() / "washer3d.xml").read_text()
    stiff = TwinModel(xml.replace('diaginertia="1.1287 1.3441 1.1287"', 'diaginertia="1e6 1e6 1e6"'), "stiff.xml")
    planar = evaluate(twin_model, [twin_model.design], stiff.machine, options=SimOptions(gravity=True))[0]
    spatial = evaluate(stiff, [stiff.design])[0]
    for k in KEYS:
        assert getattr(spatial, k) == pytest.approx(getattr(planar, k), rel=1e-3), k
    assert spatial.extra["rock_x_max_deg"] < 1e-9 and spatial.extra["tilt_max_deg"] < 1e-9


def test_3d_middle_plane_unbalance_matches_planar_steady_state(twin_model, washer3d):
    """The free tub rolls during the run-up (measured 3.3 deg), which changes the transient; the
    15 Hz steady state is mass-dominated and agrees within 0.2 % (measured 0.15 %)."""
    planar = evaluate(twin_model, [twin_model.design], options=SimOptions(gravity=True))[0]
    spatial = evaluate(washer3d, [washer3d.design])[0]
    assert spatial.x_ss_amp_mm == pytest.approx(planar.x_ss_amp_mm, rel=2e-3)
    assert spatial.z_ss_amp_mm == pytest.approx(planar.z_ss_amp_mm, rel=2e-3)
    assert spatial.extra["rock_x_max_deg"] < 1e-9 and 0.5 < spatial.extra["roll_y_max_deg"] < 10


def test_front_and_rear_loads_rock_the_tub_and_mirror_each_other(washer3d):
    loads = [washer3d.machine.replace(unbalance_offset_m=y) for y in (-0.15, 0.0, 0.15)]
    front, middle, rear = (m.extra for m in evaluate(washer3d, [washer3d.design], loads))
    assert middle["rock_x_ss_amp_deg"] < 1e-9
    assert front["rock_x_ss_amp_deg"] > 0.5 and front["tilt_max_deg"] > 1
    assert front["front_x_ss_amp_mm"] > 3 * front["rear_x_ss_amp_mm"]
    assert front["front_x_ss_amp_mm"] == pytest.approx(rear["rear_x_ss_amp_mm"], rel=1e-6)
    assert front["rear_z_ss_amp_mm"] == pytest.approx(rear["front_z_ss_amp_mm"], rel=1e-6)


def test_heavy_unbalance_walks_the_cabinet_and_a_light_one_does_not(floor):
    light, heavy = evaluate(floor, [floor.design], [floor.machine, floor.machine.replace(unbalance_mass_kg=3.0)])
    assert light.status == heavy.status == "ok"
    assert not light.extra["walked"] and light.extra["cabinet_slide_mm"] < 0.1
    assert heavy.extra["walked"] and heavy.extra["cabinet_slide_mm"] > 10 and heavy.extra["lifted"]
    # The paper's force criterion agrees on both, and the run says so.
    assert light.stepping_ok and not heavy.stepping_ok
    assert light.extra["criterion_agrees"] and heavy.extra["criterion_agrees"]


def test_floor_model_keeps_the_planar_suspension_response(twin_model, floor):
    """With the cabinet holding still, the tub's motion relative to it is washer2d's under gravity."""
    planar = evaluate(twin_model, [twin_model.design], options=SimOptions(gravity=True))[0]
    m = evaluate(floor, [floor.design])[0]
    assert m.x_ss_amp_mm == pytest.approx(planar.x_ss_amp_mm, rel=5e-3)
    assert m.z_ss_amp_mm == pytest.approx(planar.z_ss_amp_mm, rel=5e-3)


USER_XML = """
<mujoco model="user_washer">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.005" integrator="RK4" gravity="0 0 0"/>
  <custom>
    <text name="twin:tub" data="basket"/>
    <text name="twin:drum_joint" data="axle"/>
    <text name="twin:spin_actuator" data="motor"/>
    <text name="twin:unbalance" data="load"/>
    <text name="twin:cabinet" data="frame"/>
    <text name="twin:springs" data="hanger_r hanger_l"/>
    <text name="twin:dampers" data="shock_r shock_l"/>
    <text name="twin:variables" data="k c zd"/>
    <numeric name="twin:levels:k" data="5000 6000 7000 8000"/>
    <numeric name="twin:bounds:c" data="150 400"/>
    <numeric name="twin:levels:zd" data="0.10 0.14 0.18"/>
  </custom>
  <worldbody>
    <body name="frame">
      <inertial pos="0 0 0.5" mass="25" diaginertia="3 3 2"/>
      <site name="a_r" pos="0.3 0 1.0"/> <site name="a_l" pos="-0.3 0 1.0"/>
      <site name="b_r" pos="0.25 0 0.05"/> <site name="b_l" pos="-0.25 0 0.05"/>
    </body>
    <body name="basket" pos="0 0 0.5">
      <joint name="sx" type="slide" axis="1 0 0"/> <joint name="sz" type="slide" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="45" diaginertia="1 1 1"/>
      <site name="t_r" pos="0.2 0 0.25"/> <site name="t_l" pos="-0.2 0 0.25"/>
      <site name="u_r" pos="0.15 0 -0.25"/> <site name="u_l" pos="-0.15 0 -0.25"/>
      <body name="spinner">
        <joint name="axle" type="hinge" axis="0 -1 0"/>
        <inertial pos="0 0 0" mass="6" diaginertia="0.2 0.35 0.2"/>
        <body name="load" pos="0.24 0 0"><inertial pos="0 0 0" mass="1.0" diaginertia="1e-5 1e-5 1e-5"/></body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <spatial name="hanger_r" stiffness="7000" springlength="0.269258"><site site="a_r"/><site site="t_r"/></spatial>
    <spatial name="hanger_l" stiffness="7000" springlength="0.269258"><site site="a_l"/><site site="t_l"/></spatial>
    <spatial name="shock_r" damping="250"><site site="b_r"/><site site="u_r"/></spatial>
    <spatial name="shock_l" damping="250"><site site="b_l"/><site site="u_l"/></spatial>
  </tendon>
  <actuator><velocity name="motor" joint="axle" kv="120"/></actuator>
</mujoco>
"""


def test_a_model_written_only_in_xml_optimises_its_declared_variables():
    user = TwinModel(USER_XML, "user.xml")
    assert user.design.k == 7000 and user.design.names == ("k", "c", "zd")
    s = user.space()
    assert s.names == ("k", "c", "zd")
    result = optimize(user, s, GASettings(fitness="f3", population=8, generations=3, seed=1))
    best = result.best_design
    assert best.k in (5000, 6000, 7000, 8000) and 150 <= best.c <= 400 and best.zd in (0.10, 0.14, 0.18)
    # What is not declared stays as drawn: the spring anchors of the best design are the XML's.
    model = user.compile(best)
    assert np.allclose(model.site("a_r").pos, [0.3, 0, 1.0]) and np.allclose(model.site("a_l").pos, [-0.3, 0, 1.0])
    assert result.best_metrics.status == "ok" and result.best_fitness > 0
    assert np.isfinite(result.best_metrics.x_ss_amp_mm)


def test_twin_optimize_searches_the_variables_the_model_declares(tmp_path):
    import json

    from twin.cli import main

    model, j = tmp_path / "user.xml", tmp_path / "ga.json"
    model.write_text(USER_XML)
    assert main(["optimize", "--model", str(model), "--population", "6", "--generations", "2", "--quiet",
                 "--json", str(j)]) == 0
    r = json.loads(j.read_text())
    assert set(r["space"]["genes"]) == {"k", "c", "zd"} and r["space"]["genes"]["k"] == [5000, 6000, 7000, 8000]
    assert set(r["best"]["design"]) == {"k", "c", "zd"}  # not declared: kept from the XML
