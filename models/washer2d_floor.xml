<!--
  washer2d_floor: washer2d with a cabinet that can really walk (the paper's stepping, in the physics).

  The cabinet is a free body standing on four spherical rubber-less feet on the floor (Coulomb
  friction = the machine's `friction`, 0.2 by default: plastic feet on a smooth bathroom floor,
  docs/paper.md). The tub slides in x and z relative to the cabinet, with the planar model's
  suspension. The cabinet's mass is the machine mass minus the group mass, so the machine weighs
  machine_mass_kg on its feet. Gravity is on (the feet need weight to grip); the springs are
  preloaded to keep the same equilibrium. twin lets the feet settle for 1 s with the drum still
  before t = 0, then reports cabinet slide and foot lift-off beside the paper's force criterion.
-->
<mujoco model="washer2d_floor">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.005" integrator="RK4" gravity="0 0 -9.81"/>

  <custom>
    <numeric name="machine_mass_kg" data="70"/>
    <numeric name="friction" data="0.2"/>
    <!-- k c xs zs xd zd: the design the sites and tendons below were laid out from (full precision). -->
    <numeric name="design" data="6155 308.6 0.075 0.19 0.075 0.205"/>
    <!-- The paper's six design variables (docs/paper.md), declared by what each one drives. -->
    <text name="twin:variables" data="k c xs zs xd zd"/>
    <text name="twin:var:k" data="spring1.stiffness spring2.stiffness"/>
    <text name="twin:var:c" data="damper1.damping damper2.damping"/>
    <text name="twin:var:xs" data="spring1.anchor_x spring2.anchor_x*-1"/>
    <text name="twin:var:zs" data="spring1.anchor_z spring2.anchor_z"/>
    <text name="twin:var:xd" data="damper1.anchor_x damper2.anchor_x*-1"/>
    <text name="twin:var:zd" data="damper1.anchor_z*-1 damper2.anchor_z*-1"/>
    <!-- The drawn pose is the static equilibrium: twin sets the springs' rest lengths (with gravity
         on they carry the group's weight), as the paper measures motion from equilibrium. -->
    <text name="twin:rest_length" data="equilibrium"/>
    <text name="twin:feet" data="foot1 foot2 foot3 foot4"/>
    <text name="twin:floor" data="floor"/>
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
    <geom name="floor" type="plane" size="2 2 0.01" rgba="0.85 0.85 0.85 1" group="0"
          contype="1" conaffinity="1" condim="3" friction="0.2 0.005 0.0001"/>

    <!-- Cabinet: rigid, fixed to the ground. Outline 0.6 x 0.6 x 1.0 m. -->
    <body name="cabinet" pos="0 0 0">
      <freejoint name="cabinet_free"/>
      <!-- 30 kg: machine mass 70 kg minus the 40 kg group (twin rewrites it from the machine). -->
      <inertial pos="0 0 0.5" mass="30" diaginertia="3.3 3.3 1.8"/>
      <geom name="foot1" type="sphere" size="0.02" pos="0.27 0.27 0.02" contype="1" conaffinity="1"
            condim="3" friction="0.2 0.005 0.0001" rgba="0.2 0.2 0.2 1"/>
      <geom name="foot2" type="sphere" size="0.02" pos="-0.27 0.27 0.02" contype="1" conaffinity="1"
            condim="3" friction="0.2 0.005 0.0001" rgba="0.2 0.2 0.2 1"/>
      <geom name="foot3" type="sphere" size="0.02" pos="0.27 -0.27 0.02" contype="1" conaffinity="1"
            condim="3" friction="0.2 0.005 0.0001" rgba="0.2 0.2 0.2 1"/>
      <geom name="foot4" type="sphere" size="0.02" pos="-0.27 -0.27 0.02" contype="1" conaffinity="1"
            condim="3" friction="0.2 0.005 0.0001" rgba="0.2 0.2 0.2 1"/>
      <geom name="cabinet_outline" type="box" pos="0 0 0.5" size="0.3 0.3 0.5" rgba="0.6 0.6 0.65 0.15"/>
      <!-- Anchors = tub attachment at equilibrium + element vector (written by twin.model). -->
      <site name="spring1_cabinet" pos="0.175 0 0.95"/>
      <site name="spring2_cabinet" pos="-0.175 0 0.95"/>
      <site name="damper1_cabinet" pos="0.175 0 0.035"/>
      <site name="damper2_cabinet" pos="-0.175 0 0.035"/>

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
