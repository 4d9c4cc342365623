<!-- washer2d_sidemotor spelled another way: the motor a part of its own (parts/motor.xml), an <asset><model> put on the tub with <attach>. Its compiled world geometry equals
     models/washer2d_sidemotor.xml's (tests/test_mjcf_idioms.py checks that first). -->
<mujoco model="washer2d_sidemotor">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.00025" integrator="implicitfast" gravity="0 0 -9.81"/>

  <custom>
    <numeric name="machine_mass_kg" data="75"/>
    <numeric name="friction" data="0.2"/>
    <text name="twin:variables" data="k_r k_l fric x_l zd cw"/>
    <text name="twin:var:k_r" data="hanger_r.stiffness"/>
    <text name="twin:var:k_l" data="hanger_l.stiffness"/>
    <text name="twin:var:fric" data="shock_r.frictionloss shock_l.frictionloss"/>
    <text name="twin:var:x_l" data="hanger_l.anchor_x*-1"/>
    <text name="twin:var:zd" data="shock_r.anchor_z*-1 shock_l.anchor_z*-1"/>
    <text name="twin:var:cw" data="counterweight.mass"/>
    <numeric name="twin:levels:k_r" data="5000 6000 7000 8000"/>
    <numeric name="twin:levels:k_l" data="7000 8000 9000 10000 11000"/>
    <numeric name="twin:bounds:fric" data="10 80"/>
    <numeric name="twin:bounds:x_l" data="0.05 0.14"/>
    <numeric name="twin:levels:zd" data="0.14 0.17 0.2 0.23"/>
    <numeric name="twin:bounds:cw" data="1 10"/>
  </custom>

  <asset>
    <model name="motor_part" file="parts/motor.xml"/>
  </asset>

  <visual>
    <global offwidth="1280" offheight="960"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0" group="1"/>
    <site size="0.012" group="2"/>
    <tendon width="0.006"/>
  </default>

  <worldbody>
    <light pos="0 -2 2" dir="0 1 -1"/>
    <geom name="floor" type="plane" size="1 1 0.01" rgba="0.85 0.85 0.85 1" group="0"/>

    <body name="cabinet" pos="0 0 0">
      <inertial pos="0 0 0.5" mass="30" diaginertia="3.3 3.3 1.8"/>
      <geom name="cabinet_outline" type="box" pos="0 0 0.5" size="0.3 0.3 0.5" rgba="0.6 0.6 0.65 0.15"/>
      <site name="hanger_r_anchor" pos="0.175 0 0.95"/>
      <site name="hanger_l_anchor" pos="-0.28 0 0.86"/>
      <site name="shock_r_anchor" pos="0.16 0 0.05"/>
      <site name="shock_l_anchor" pos="-0.16 0 0.05"/>
    </body>

    <body name="tub" pos="0 0 0.5">
      <joint name="tub_x" type="slide" axis="1 0 0"/>
      <joint name="tub_z" type="slide" axis="0 0 1"/>
      <joint name="tub_roll" type="hinge" axis="0 -1 0"/>
      <!-- 27.288 kg: group 45 kg less drum 5, motor 6, counterweight 6 and unbalance 0.712. -->
      <inertial pos="0 0 0" mass="27.288" diaginertia="1.1 1.3 1.1"/>
      <geom name="tub_shell" type="cylinder" size="0.28 0.2" euler="1.5707963267948966 0 0" rgba="0.3 0.5 0.8 0.5"/>
      <site name="tub_center" pos="0 0 0"/>
      <site name="imu" pos="0 0 0"/>
      <site name="hanger_r_tub" pos="0.1 0 0.26"/>
      <site name="hanger_l_tub" pos="-0.19 0 0.25"/>
      <site name="shock_r_tub" pos="0.16 0 -0.255"/>
      <site name="shock_l_tub" pos="-0.16 0 -0.255"/>

      <frame pos="0.22 0 -0.18">
        <attach model="motor_part" body="motor" prefix="part_"/>
      </frame>
      <body name="counterweight" pos="-0.2 0 0.2">
        <inertial pos="0 0 0" mass="6" diaginertia="0.005 0.005 0.005"/>
        <geom name="counterweight_block" type="box" size="0.05 0.1 0.04" rgba="0.55 0.5 0.45 1"/>
      </body>
      <body name="drum" pos="0 0 0">
        <joint name="drum_spin" type="hinge" axis="0 -1 0"/>
        <inertial pos="0 0 0" mass="5" diaginertia="0.16 0.3 0.16"/>
        <geom name="drum_shell" type="cylinder" size="0.25 0.18" euler="1.5707963267948966 0 0" rgba="0.8 0.8 0.85 0.6"/>
        <body name="unbalance" pos="0.25 0 0">
          <inertial pos="0 0 0" mass="0.712" diaginertia="1e-5 1e-5 1e-5"/>
          <geom name="unbalance_marker" type="sphere" size="0.025" rgba="0.9 0.2 0.2 1"/>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <spatial name="hanger_r" stiffness="6000" springlength="0.151" rgba="0.2 0.7 0.2 1">
      <site site="hanger_r_anchor"/>
      <site site="hanger_r_tub"/>
    </spatial>
    <spatial name="hanger_l" stiffness="9000" springlength="0.1215" rgba="0.2 0.7 0.2 1">
      <site site="hanger_l_anchor"/>
      <site site="hanger_l_tub"/>
    </spatial>
    <spatial name="shock_r" damping="30" frictionloss="45" solreffriction="0.002 1" rgba="0.8 0.5 0.1 1">
      <site site="shock_r_anchor"/>
      <site site="shock_r_tub"/>
    </spatial>
    <spatial name="shock_l" damping="30" frictionloss="45" solreffriction="0.002 1" rgba="0.8 0.5 0.1 1">
      <site site="shock_l_anchor"/>
      <site site="shock_l_tub"/>
    </spatial>
  </tendon>

  <actuator>
    <velocity name="spin" joint="drum_spin" kv="100"/>
  </actuator>
</mujoco>
