<mujoco>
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
</mujoco>
