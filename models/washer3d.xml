<!--
  washer3d: the oscillation group as a free 6-DOF body (the paper's future work, docs/paper.md).

  Frame as washer2d: x across the drum axis, z up, y along the drum axis (front at -y). The tub
  hangs from front and rear spring pairs and sits on front and rear damper pairs; each pair has
  the planar model's geometry, and each element carries half of the per-side k and c, so the
  design variables mean what they mean in washer2d. The drum spins about -y; the engine includes
  its gyroscopic coupling with the tub's rotation. The unbalance sits in the middle plane (y = 0);
  move it with the machine parameter unbalance_offset_m (+ towards the rear) for a front or rear load.
  The elements attach at the tub's sides (x = +-0.22 m, z = +-0.17 m) so that they resist the
  tub's roll about the drum axis (about 0.14 m lever arm); the motor's reaction torque while the
  drum accelerates rolls the tub a little, physics the planar paper model leaves out. The cabinet
  outline is 0.72 m wide to hold the widest anchors of the paper's gene ranges.
-->
<mujoco model="washer3d">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.005" integrator="RK4" gravity="0 0 -9.81"/>

  <custom>
    <numeric name="machine_mass_kg" data="70"/>
    <numeric name="friction" data="0.2"/>
    <numeric name="design" data="6155 308.6 0.075 0.19 0.075 0.205"/>
    <!-- The paper's six, on front/rear pairs: each element carries half of a side's k and c. -->
    <text name="twin:variables" data="k c xs zs xd zd"/>
    <text name="twin:var:k" data="spring1_front.stiffness*0.5 spring1_rear.stiffness*0.5 spring2_front.stiffness*0.5 spring2_rear.stiffness*0.5"/>
    <text name="twin:var:c" data="damper1_front.damping*0.5 damper1_rear.damping*0.5 damper2_front.damping*0.5 damper2_rear.damping*0.5"/>
    <text name="twin:var:xs" data="spring1_front.anchor_x spring1_rear.anchor_x spring2_front.anchor_x*-1 spring2_rear.anchor_x*-1"/>
    <text name="twin:var:zs" data="spring1_front.anchor_z spring1_rear.anchor_z spring2_front.anchor_z spring2_rear.anchor_z"/>
    <text name="twin:var:xd" data="damper1_front.anchor_x damper1_rear.anchor_x damper2_front.anchor_x*-1 damper2_rear.anchor_x*-1"/>
    <text name="twin:var:zd" data="damper1_front.anchor_z*-1 damper1_rear.anchor_z*-1 damper2_front.anchor_z*-1 damper2_rear.anchor_z*-1"/>
    <text name="twin:rest_length" data="equilibrium"/>
    <text name="twin:springs" data="spring1_front spring2_front spring1_rear spring2_rear"/>
    <text name="twin:dampers" data="damper1_front damper2_front damper1_rear damper2_rear"/>
    <!-- Two springs per plane cannot hold x, z and the roll about the drum axis: like a real tub,
         this one hangs as a pendulum, so its spring preload under gravity is part of the model. -->
    <numeric name="twin:gravity" data="1"/>
    <text name="twin:front" data="tub_front"/>
    <text name="twin:rear" data="tub_rear"/>
    <!-- The cabinet is held still, but it has feet: the 3D stepping criteria (translational,
         rotational, lift margins) hold the forces and moments on it against their friction. -->
    <text name="twin:feet" data="foot1 foot2 foot3 foot4"/>
  </custom>

  <default>
    <geom contype="0" conaffinity="0" group="1"/>
    <site size="0.012" group="2"/>
    <tendon width="0.006"/>
  </default>

  <worldbody>
    <light pos="0 -2 2" dir="0 1 -1"/>
    <geom name="floor" type="plane" size="1 1 0.01" rgba="0.85 0.85 0.85 1" group="0"/>
    <body name="cabinet" pos="0 0 0">
      <inertial pos="0 0 0.5" mass="29.288" diaginertia="3.3 3.3 1.8"/>
      <geom name="cabinet_outline" type="box" pos="0 0 0.5" size="0.36 0.3 0.5" rgba="0.6 0.6 0.65 0.15"/>
      <!-- Feet as washer3d_floor has them (they touch nothing here: the cabinet is fixed). -->
      <geom name="foot1" type="sphere" size="0.02" pos="0.32 -0.26 0.02" rgba="0.2 0.2 0.2 1"/>
      <geom name="foot2" type="sphere" size="0.02" pos="-0.32 -0.26 0.02" rgba="0.2 0.2 0.2 1"/>
      <geom name="foot3" type="sphere" size="0.02" pos="0.32 0.26 0.02" rgba="0.2 0.2 0.2 1"/>
      <geom name="foot4" type="sphere" size="0.02" pos="-0.32 0.26 0.02" rgba="0.2 0.2 0.2 1"/>
      <site name="spring1_front_cabinet" pos="0.295 -0.15 0.86"/>
      <site name="damper1_front_cabinet" pos="0.295 -0.15 0.125"/>
      <site name="spring2_front_cabinet" pos="-0.295 -0.15 0.86"/>
      <site name="damper2_front_cabinet" pos="-0.295 -0.15 0.125"/>
      <site name="spring1_rear_cabinet" pos="0.295 0.15 0.86"/>
      <site name="damper1_rear_cabinet" pos="0.295 0.15 0.125"/>
      <site name="spring2_rear_cabinet" pos="-0.295 0.15 0.86"/>
      <site name="damper2_rear_cabinet" pos="-0.295 0.15 0.125"/>
    </body>

    <body name="tub" pos="0 0 0.5">
      <freejoint name="tub_free"/>
      <!-- 34.288 kg; a 0.56 m x 0.40 m cylinder about y: Iyy = m r^2 / 2, Ixx = Izz = m (3 r^2 + L^2) / 12 -->
      <inertial pos="0 0 0" mass="34.288" diaginertia="1.1287 1.3441 1.1287"/>
      <geom name="tub_shell" type="cylinder" size="0.28 0.2" euler="1.5707963267948966 0 0" rgba="0.3 0.5 0.8 0.5"/>
      <site name="tub_center" pos="0 0 0"/>
      <site name="imu" pos="0 0 0"/>
      <site name="tub_front" pos="0 -0.2 0"/>
      <site name="tub_rear" pos="0 0.2 0"/>
      <site name="spring1_front_tub" pos="0.22 -0.15 0.17"/>
      <site name="damper1_front_tub" pos="0.22 -0.15 -0.17"/>
      <site name="spring2_front_tub" pos="-0.22 -0.15 0.17"/>
      <site name="damper2_front_tub" pos="-0.22 -0.15 -0.17"/>
      <site name="spring1_rear_tub" pos="0.22 0.15 0.17"/>
      <site name="damper1_rear_tub" pos="0.22 0.15 -0.17"/>
      <site name="spring2_rear_tub" pos="-0.22 0.15 0.17"/>
      <site name="damper2_rear_tub" pos="-0.22 0.15 -0.17"/>
      <body name="drum" pos="0 0 0">
        <joint name="drum_spin" type="hinge" axis="0 -1 0"/>
        <inertial pos="0 0 0" mass="5" diaginertia="0.16 0.3 0.16"/>
        <geom name="drum_shell" type="cylinder" size="0.25 0.18" euler="1.5707963267948966 0 0" rgba="0.8 0.8 0.85 0.6"/>
        <body name="unbalance" pos="0.25 0 0">
          <inertial pos="0 0 0" mass="0.712" diaginertia="1e-5 1e-5 1e-5"/>
          <geom name="unbalance_marker" type="sphere" size="0.025" rgba="0.9 0.2 0.2 1"/>
          <site name="unbalance_site" pos="0 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <spatial name="spring1_front" stiffness="3077.5" rgba="0.2 0.7 0.2 1">
      <site site="spring1_front_cabinet"/>
      <site site="spring1_front_tub"/>
    </spatial>
    <spatial name="damper1_front" damping="154.3" rgba="0.8 0.5 0.1 1">
      <site site="damper1_front_cabinet"/>
      <site site="damper1_front_tub"/>
    </spatial>
    <spatial name="spring2_front" stiffness="3077.5" rgba="0.2 0.7 0.2 1">
      <site site="spring2_front_cabinet"/>
      <site site="spring2_front_tub"/>
    </spatial>
    <spatial name="damper2_front" damping="154.3" rgba="0.8 0.5 0.1 1">
      <site site="damper2_front_cabinet"/>
      <site site="damper2_front_tub"/>
    </spatial>
    <spatial name="spring1_rear" stiffness="3077.5" rgba="0.2 0.7 0.2 1">
      <site site="spring1_rear_cabinet"/>
      <site site="spring1_rear_tub"/>
    </spatial>
    <spatial name="damper1_rear" damping="154.3" rgba="0.8 0.5 0.1 1">
      <site site="damper1_rear_cabinet"/>
      <site site="damper1_rear_tub"/>
    </spatial>
    <spatial name="spring2_rear" stiffness="3077.5" rgba="0.2 0.7 0.2 1">
      <site site="spring2_rear_cabinet"/>
      <site site="spring2_rear_tub"/>
    </spatial>
    <spatial name="damper2_rear" damping="154.3" rgba="0.8 0.5 0.1 1">
      <site site="damper2_rear_cabinet"/>
      <site site="damper2_rear_tub"/>
    </spatial>
  </tendon>

  <actuator>
    <velocity name="spin" joint="drum_spin" kv="100"/>
  </actuator>

  <sensor>
    <framepos name="tub_pos" objtype="site" objname="tub_center"/>
    <accelerometer name="tub_acc" site="imu"/>
  </sensor>
</mujoco>
