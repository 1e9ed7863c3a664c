<!-- A power strip lying on the table, its socket facing up: two 2.3 x 7.1 mm slots, 15 mm deep, 12.7 mm
     apart along x. Two bodies, as usb_port.xml: "socket" (the target, first) is the 40 x 28 mm faceplate
     around the slots, whose pose in the strip varies per unit (Task.target_jitter); "strip" is the fixed
     housing, a dark base (the slots' floor) and a white frame level with the faceplate, hiding its edges:
     its 56 x 44 mm outline does not say where the slots are. The faceplate covers the frame's 32 x 19 mm
     window at every jitter. -->
<mujoco model="power_socket">
  <asset>
    <material name="strip_plastic" rgba="0.95 0.95 0.93 1"/>
    <material name="strip_dark" rgba="0.3 0.3 0.3 1"/>
  </asset>
  <worldbody>
    <body name="socket">
      <geom name="centre" type="box" size="0.0052 0.014 0.0075" pos="0 0 0.0225" material="strip_plastic"/>
      <geom name="outer_a" type="box" size="0.00625 0.014 0.0075" pos="0.01375 0 0.0225" material="strip_plastic"/>
      <geom name="outer_b" type="box" size="0.00625 0.014 0.0075" pos="-0.01375 0 0.0225" material="strip_plastic"/>
      <geom name="side_a_yp" type="box" size="0.00115 0.005225 0.0075" pos="0.00635 0.008775 0.0225" material="strip_plastic"/>
      <geom name="side_a_yn" type="box" size="0.00115 0.005225 0.0075" pos="0.00635 -0.008775 0.0225" material="strip_plastic"/>
      <geom name="side_b_yp" type="box" size="0.00115 0.005225 0.0075" pos="-0.00635 0.008775 0.0225" material="strip_plastic"/>
      <geom name="side_b_yn" type="box" size="0.00115 0.005225 0.0075" pos="-0.00635 -0.008775 0.0225" material="strip_plastic"/>
      <site name="bottom_a" pos="0.00635 0 0.015" size="0.001"/>
      <site name="bottom_b" pos="-0.00635 0 0.015" size="0.001"/>
      <site name="bottom" pos="0 0 0.015" size="0.001"/>
    </body>
    <body name="strip">
      <geom name="base" type="box" size="0.028 0.022 0.0075" pos="0 0 0.0075" material="strip_dark"/>
      <geom name="frame_xp" type="box" size="0.006 0.022 0.0075" pos="0.022 0 0.0225" material="strip_plastic"/>
      <geom name="frame_xn" type="box" size="0.006 0.022 0.0075" pos="-0.022 0 0.0225" material="strip_plastic"/>
      <geom name="frame_yp" type="box" size="0.016 0.00625 0.0075" pos="0 0.01575 0.0225" material="strip_plastic"/>
      <geom name="frame_yn" type="box" size="0.016 0.00625 0.0075" pos="0 -0.01575 0.0225" material="strip_plastic"/>
    </body>
  </worldbody>
</mujoco>
