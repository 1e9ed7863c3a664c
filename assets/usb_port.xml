<!-- A USB port in a hub lying on the table, facing up: a 12.8 x 5.3 mm hole, 12 mm deep.
     Two bodies. "port" (the target, first) is the 48 x 26 mm faceplate around the hole, four boxes, whose pose in
     the hub varies from unit to unit (a reset shifts it by a few millimetres and turns it by a few degrees,
     Task.target_jitter). "hub" is the fixed housing: the base, whose light top is the hole's floor, and a
     frame around the faceplate, level with it and of the same plastic, so that the faceplate's edges are
     hidden: the hub's outline (60 x 36 mm) says where the hub is, not where the hole is. The faceplate covers
     the frame's 40 x 16 mm window at every jitter and stays inside the outline (tests/test_tasks.py).
     Frames: each body's origin on the table, below the hole's axis (port) or the hub's centre (hub). -->
<mujoco model="usb_port">
  <asset>
    <material name="hub_plastic" rgba="0.18 0.18 0.2 1"/>
    <material name="port_metal" rgba="0.6 0.6 0.62 1"/>
  </asset>
  <worldbody>
    <body name="port">
      <geom name="wall_xp" type="box" size="0.0088 0.013 0.006" pos="0.0152 0 0.019" material="hub_plastic"/>
      <geom name="wall_xn" type="box" size="0.0088 0.013 0.006" pos="-0.0152 0 0.019" material="hub_plastic"/>
      <geom name="wall_yp" type="box" size="0.0064 0.005175 0.006" pos="0 0.007825 0.019" material="hub_plastic"/>
      <geom name="wall_yn" type="box" size="0.0064 0.005175 0.006" pos="0 -0.007825 0.019" material="hub_plastic"/>
      <site name="port_bottom" pos="0 0 0.013" size="0.0015"/>
      <site name="port_entrance" pos="0 0 0.025" size="0.0015"/>
    </body>
    <body name="hub">
      <geom name="hub_base" type="box" size="0.03 0.018 0.0065" pos="0 0 0.0065" material="port_metal"/>
      <geom name="frame_xp" type="box" size="0.005 0.018 0.006" pos="0.025 0 0.019" material="hub_plastic"/>
      <geom name="frame_xn" type="box" size="0.005 0.018 0.006" pos="-0.025 0 0.019" material="hub_plastic"/>
      <geom name="frame_yp" type="box" size="0.02 0.005 0.006" pos="0 0.013 0.019" material="hub_plastic"/>
      <geom name="frame_yn" type="box" size="0.02 0.005 0.006" pos="0 -0.013 0.019" material="hub_plastic"/>
    </body>
  </worldbody>
</mujoco>
