<!-- A lock set in a block on the table, keyway facing up: 2.6 x 8.6 mm, 20 mm deep. Two bodies, as
     usb_port.xml: "lock" (the target, first) is the 28 x 20 mm steel face around the keyway, whose pose in
     the block varies per unit (Task.target_jitter); "block" is the fixed housing, a dark base (the keyway's
     floor) and a steel frame level with the face, hiding its edges: the block's 40 x 40 mm outline does not
     say where the keyway is. The face covers the frame's 20 x 12 mm window at every jitter. -->
<mujoco model="lock">
  <asset>
    <material name="lock_steel" rgba="0.55 0.56 0.6 1"/>
    <material name="lock_dark" rgba="0.12 0.12 0.13 1"/>
  </asset>
  <worldbody>
    <body name="lock">
      <geom name="wall_xp" type="box" size="0.00485 0.01 0.01" pos="0.00915 0 0.02" material="lock_steel"/>
      <geom name="wall_xn" type="box" size="0.00485 0.01 0.01" pos="-0.00915 0 0.02" material="lock_steel"/>
      <geom name="wall_yp" type="box" size="0.0043 0.00435 0.01" pos="0 0.00565 0.02" material="lock_steel"/>
      <geom name="wall_yn" type="box" size="0.0043 0.00435 0.01" pos="0 -0.00565 0.02" material="lock_steel"/>
      <site name="bottom" pos="0 0 0.01" size="0.001"/>
    </body>
    <body name="block">
      <geom name="base" type="box" size="0.02 0.02 0.005" pos="0 0 0.005" material="lock_dark"/>
      <geom name="frame_xp" type="box" size="0.005 0.02 0.01" pos="0.015 0 0.02" material="lock_steel"/>
      <geom name="frame_xn" type="box" size="0.005 0.02 0.01" pos="-0.015 0 0.02" material="lock_steel"/>
      <geom name="frame_yp" type="box" size="0.01 0.007 0.01" pos="0 0.013 0.02" material="lock_steel"/>
      <geom name="frame_yn" type="box" size="0.01 0.007 0.01" pos="0 -0.013 0.02" material="lock_steel"/>
    </body>
  </worldbody>
</mujoco>
