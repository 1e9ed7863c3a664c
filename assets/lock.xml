<!-- A lock cylinder set in a block on the table, keyway facing up: 2.6 x 8.6 mm, 20 mm deep. -->
<mujoco model="lock">
  <asset>
    <material name="lock_steel" rgba="0.55 0.56 0.6 1"/>
    <material name="lock_face" rgba="0.8 0.7 0.35 1"/>
  </asset>
  <worldbody>
    <body name="lock">
      <geom name="base" type="box" size="0.02 0.02 0.005" pos="0 0 0.005" material="lock_steel"/>
      <geom name="wall_xp" type="box" size="0.00785 0.02 0.01" pos="0.01215 0 0.02" material="lock_steel"/>
      <geom name="wall_xn" type="box" size="0.00785 0.02 0.01" pos="-0.01215 0 0.02" material="lock_steel"/>
      <geom name="wall_yp" type="box" size="0.0043 0.00935 0.01" pos="0 0.01065 0.02" material="lock_face"/>
      <geom name="wall_yn" type="box" size="0.0043 0.00935 0.01" pos="0 -0.01065 0.02" material="lock_face"/>
      <site name="bottom" pos="0 0 0.01" size="0.001"/>
    </body>
  </worldbody>
</mujoco>
