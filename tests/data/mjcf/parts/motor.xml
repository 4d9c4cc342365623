<!-- The side motor as a part of its own, for <attach> (tests/data/mjcf/attach.xml). -->
<mujoco model="motor">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <default>
    <geom contype="0" conaffinity="0" group="1"/>
  </default>
  <worldbody>
    <body name="motor">
      <inertial pos="0 0 0" mass="6" diaginertia="0.01 0.01 0.01"/>
      <geom name="motor_case" type="cylinder" size="0.05 0.07" euler="1.5707963267948966 0 0" rgba="0.35 0.35 0.35 1"/>
    </body>
  </worldbody>
</mujoco>
