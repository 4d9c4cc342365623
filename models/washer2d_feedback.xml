<!--
  washer2d_feedback: washer2d_semiactive (the paper's machine with both dampers semi-active,
  c(t) = c_low + (c_high - c_low) s(t), ds/dt = (u - s) / tau_s) under a feedback law instead of
  the schedule: u = 1 once the tub's displacement amplitude, estimated from the accelerometer
  (src/twin/sim/control.py states the estimator), reaches on_mm, and 0 once it falls to off_mm;
  sampled at sample_hz, acting delay_s later. docs/contract.md describes it.

  Frame: x across the drum axis (horizontal), z vertical, y along the drum axis.
  The tub translates in x and z only (two slide joints); the drum spins on a hinge whose
  angle beta grows from +x towards +z (hinge axis -y). The unbalance is a real point-like
  mass on the drum at radius r and initial angle beta0 (its position in the drum frame).

  Design (paper's original, Table 2): k = 6155 N/m, c = 308.6 N s/m, xs = 0.075 m,
  zs = 0.19 m, xd = 0.075 m, zd = 0.205 m. The vector from each tub attachment to its
  cabinet anchor at equilibrium is spring1 (+xs, +zs), spring2 (-xs, +zs),
  damper1 (+xd, -zd), damper2 (-xd, -zd).

  Machine (default until calibration): group mass 40 kg (tub 34.288 + drum 5 + unbalance
  0.712), unbalance 0.712 kg at 0.25 m, beta0 = 0, machine mass 70 kg, floor friction 0.2.

  Names are the contract with src/twin/names.py; every element the code uses is named.
-->
<mujoco model="washer2d_feedback">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.005" integrator="RK4" gravity="0 0 0"/>

  <custom>
    <numeric name="machine_mass_kg" data="70"/>
    <numeric name="friction" data="0.2"/>
    <!-- k c xs zs xd zd: the design the sites and tendons below were laid out from (full precision). -->
    <numeric name="design" data="6155 308.6 0.075 0.19 0.075 0.205 1200 7 5"/>
    <!-- The paper's six design variables, declared by what each one drives, and the law's three. -->
    <text name="twin:variables" data="k c xs zs xd zd c_hi on off"/>
    <text name="twin:var:k" data="spring1.stiffness spring2.stiffness"/>
    <text name="twin:var:c" data="damper1.damping damper2.damping"/>
    <text name="twin:var:xs" data="spring1.anchor_x spring2.anchor_x*-1"/>
    <text name="twin:var:zs" data="spring1.anchor_z spring2.anchor_z"/>
    <text name="twin:var:xd" data="damper1.anchor_x damper2.anchor_x*-1"/>
    <text name="twin:var:zd" data="damper1.anchor_z*-1 damper2.anchor_z*-1"/>
    <text name="twin:var:c_hi" data="control.c_high"/>
    <text name="twin:var:on" data="control.on_mm"/>
    <text name="twin:var:off" data="control.off_mm"/>
    <numeric name="twin:levels:c_hi" data="400 600 800 1000 1200 1400 1700 2000"/>
    <numeric name="twin:levels:on" data="6 6.5 7 7.5 8 9 10 12"/>
    <numeric name="twin:levels:off" data="3 3.5 4 4.5 5 5.5"/>
    <!-- The semi-active dampers and their law. -->
    <text name="twin:semiactive" data="damper1 damper2"/>
    <text name="twin:control" data="amplitude"/>
    <numeric name="twin:control:c_high" data="1200"/>  <!-- N s/m, the on state -->
    <numeric name="twin:control:tau_s" data="0.015"/>  <!-- s, the damper's response time -->
    <numeric name="twin:control:on_mm" data="7"/>       <!-- mm, switch on at this amplitude -->
    <numeric name="twin:control:off_mm" data="5"/>      <!-- mm, and off at this one -->
    <numeric name="twin:control:sample_hz" data="100"/> <!-- Hz, the controller's sample rate -->
    <numeric name="twin:control:delay_s" data="0.01"/>  <!-- s, from a sample to the command acting -->
    <!-- The drawn pose is the static equilibrium: twin sets the springs' rest lengths (with gravity
         on they carry the group's weight), as the paper measures motion from equilibrium. -->
    <text name="twin:rest_length" data="equilibrium"/>
  </custom>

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

    <!-- Cabinet: rigid, fixed to the ground. Outline 0.6 x 0.6 x 1.0 m. -->
    <body name="cabinet" pos="0 0 0">
      <inertial pos="0 0 0.5" mass="29.288" diaginertia="3.3 3.3 1.8"/>
      <geom name="cabinet_outline" type="box" pos="0 0 0.5" size="0.3 0.3 0.5" rgba="0.6 0.6 0.65 0.15"/>
      <!-- Anchors = tub attachment at equilibrium + element vector (written by twin.model). -->
      <site name="spring1_cabinet" pos="0.175 0 0.95"/>
      <site name="spring2_cabinet" pos="-0.175 0 0.95"/>
      <site name="damper1_cabinet" pos="0.175 0 0.035"/>
      <site name="damper2_cabinet" pos="-0.175 0 0.035"/>
    </body>

    <!-- Oscillation group: tub (+ motor, counterweights) translating in the x-z plane. -->
    <body name="tub" pos="0 0 0.5">
      <joint name="tub_x" type="slide" axis="1 0 0"/>
      <joint name="tub_z" type="slide" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="34.288" diaginertia="1.2 1.0 1.2"/>
      <geom name="tub_shell" type="cylinder" size="0.28 0.2" euler="1.5707963267948966 0 0" rgba="0.3 0.5 0.8 0.5"/>
      <site name="tub_center" pos="0 0 0"/>
      <site name="imu" pos="0 0 0"/>
      <site name="spring1_tub" pos="0.1 0 0.26"/>
      <site name="spring2_tub" pos="-0.1 0 0.26"/>
      <site name="damper1_tub" pos="0.1 0 -0.26"/>
      <site name="damper2_tub" pos="-0.1 0 -0.26"/>

      <body name="drum" pos="0 0 0">
        <joint name="drum_spin" type="hinge" axis="0 -1 0"/>
        <inertial pos="0 0 0" mass="5" diaginertia="0.16 0.3 0.16"/>
        <geom name="drum_shell" type="cylinder" size="0.25 0.18" euler="1.5707963267948966 0 0" rgba="0.8 0.8 0.85 0.6"/>
        <!-- Unbalance: m_u = 0.712 kg at r = 0.25 m, beta0 = 0 (pos = r cos beta0, 0, r sin beta0). -->
        <body name="unbalance" pos="0.25 0 0">
          <inertial pos="0 0 0" mass="0.712" diaginertia="1e-5 1e-5 1e-5"/>
          <geom name="unbalance_marker" type="sphere" size="0.025" rgba="0.9 0.2 0.2 1"/>
          <site name="unbalance_site" pos="0 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <spatial name="spring1" stiffness="6155" damping="0" rgba="0.2 0.7 0.2 1">
      <site site="spring1_cabinet"/>
      <site site="spring1_tub"/>
    </spatial>
    <spatial name="spring2" stiffness="6155" damping="0" rgba="0.2 0.7 0.2 1">
      <site site="spring2_cabinet"/>
      <site site="spring2_tub"/>
    </spatial>
    <spatial name="damper1" stiffness="0" damping="308.6" rgba="0.8 0.5 0.1 1">
      <site site="damper1_cabinet"/>
      <site site="damper1_tub"/>
    </spatial>
    <spatial name="damper2" stiffness="0" damping="308.6" rgba="0.8 0.5 0.1 1">
      <site site="damper2_cabinet"/>
      <site site="damper2_tub"/>
    </spatial>
  </tendon>

  <actuator>
    <!-- Spin-speed servo; twin adds inertia feed-forward to its command (twin.simulation). -->
    <velocity name="spin" joint="drum_spin" kv="100"/>
  </actuator>

  <sensor>
    <framepos name="tub_pos" objtype="site" objname="tub_center"/>
    <framelinvel name="tub_vel" objtype="site" objname="tub_center"/>
    <accelerometer name="tub_acc" site="imu"/>
    <jointpos name="drum_angle" joint="drum_spin"/>
    <jointvel name="drum_speed" joint="drum_spin"/>
    <tendonpos name="spring1_length" tendon="spring1"/>
    <tendonvel name="spring1_velocity" tendon="spring1"/>
    <tendonpos name="spring2_length" tendon="spring2"/>
    <tendonvel name="spring2_velocity" tendon="spring2"/>
    <tendonpos name="damper1_length" tendon="damper1"/>
    <tendonvel name="damper1_velocity" tendon="damper1"/>
    <tendonpos name="damper2_length" tendon="damper2"/>
    <tendonvel name="damper2_velocity" tendon="damper2"/>
    <framepos name="spring1_tub_pos" objtype="site" objname="spring1_tub"/>
    <framepos name="spring2_tub_pos" objtype="site" objname="spring2_tub"/>
    <framepos name="damper1_tub_pos" objtype="site" objname="damper1_tub"/>
    <framepos name="damper2_tub_pos" objtype="site" objname="damper2_tub"/>
    <framepos name="spring1_cabinet_pos" objtype="site" objname="spring1_cabinet"/>
    <framepos name="spring2_cabinet_pos" objtype="site" objname="spring2_cabinet"/>
    <framepos name="damper1_cabinet_pos" objtype="site" objname="damper1_cabinet"/>
    <framepos name="damper2_cabinet_pos" objtype="site" objname="damper2_cabinet"/>
  </sensor>
</mujoco>
