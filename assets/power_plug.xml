<!-- A two-prong (NEMA 1) plug, attached to the skin pad's "tool_mount". Blades 1.5 x 6.3 x 15 mm, 12.7 mm
     apart along x; the socket's slots (power_socket.xml) are 2.3 x 7.1 mm: 0.4 mm clearance per side. -->
<mujoco model="power_plug">
  <asset>
    <material name="plug_body" rgba="0.92 0.92 0.9 1"/>
    <material name="prong_brass" rgba="0.85 0.7 0.35 1"/>
  </asset>
  <worldbody>
    <body name="plug" pos="0 -0.006 -0.006">
      <geom name="body" type="box" size="0.014 0.006 0.012" mass="0.02" material="plug_body"/>
      <geom name="prong_a" type="box" size="0.00075 0.00315 0.0075" pos="0.00635 0 -0.0195" mass="0.002"
            material="prong_brass" friction="0.3 0.005 0.0001"/>
      <geom name="prong_b" type="box" size="0.00075 0.00315 0.0075" pos="-0.00635 0 -0.0195" mass="0.002"
            material="prong_brass" friction="0.3 0.005 0.0001"/>
      <site name="tip_a" pos="0.00635 0 -0.027" size="0.001"/>
      <site name="tip_b" pos="-0.00635 0 -0.027" size="0.001"/>
      <site name="tip" pos="0 0 -0.027" size="0.001"/>
    </body>
  </worldbody>
</mujoco>
