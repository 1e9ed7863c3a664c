<!-- A key, attached to the skin pad's "tool_mount": a bow held in the fingers and a blade 2.0 x 8.0 x 20 mm;
     the keyway (lock.xml) is 2.6 x 8.6 mm: 0.3 mm clearance per side. -->
<mujoco model="key">
  <asset>
    <material name="key_brass" rgba="0.78 0.66 0.3 1"/>
  </asset>
  <worldbody>
    <body name="key" pos="0 -0.002 -0.006">
      <geom name="bow" type="box" size="0.012 0.002 0.012" mass="0.006" material="key_brass"/>
      <geom name="blade" type="box" size="0.004 0.001 0.01" pos="0 0 -0.022" mass="0.002" material="key_brass"
            friction="0.3 0.005 0.0001"/>
      <site name="tip" pos="0 0 -0.032" size="0.001"/>
    </body>
  </worldbody>
</mujoco>
