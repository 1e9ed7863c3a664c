<!-- The pick task's block: a 4 cm cube on a free joint. Frame: resting on the table. -->
<mujoco model="block">
  <asset>
    <material name="block_red" rgba="0.8 0.15 0.12 1"/>
  </asset>
  <worldbody>
    <body name="block" pos="0 0 0.02">
      <freejoint name="block"/>
      <geom name="block" type="box" size="0.02 0.02 0.02" mass="0.05" material="block_red" friction="1.0 0.005 0.0001"/>
      <site name="center" size="0.002"/>
    </body>
  </worldbody>
</mujoco>
