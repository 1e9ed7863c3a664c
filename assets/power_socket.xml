<!-- A power strip lying on the table, its socket facing up: two 2.3 x 7.1 mm slots, 15 mm deep, 12.7 mm
     apart along x. Built from boxes around the slots. Frame: the strip's centre on the table. -->
<mujoco model="power_socket">
  <asset>
    <material name="strip_plastic" rgba="0.95 0.95 0.93 1"/>
  </asset>
  <worldbody>
    <body name="socket">
      <geom name="base" type="box" size="0.025 0.02 0.0075" pos="0 0 0.0075" material="strip_plastic"/>
      <geom name="centre" type="box" size="0.0052 0.02 0.0075" pos="0 0 0.0225" material="strip_plastic"/>
      <geom name="outer_a" type="box" size="0.00875 0.02 0.0075" pos="0.01625 0 0.0225" material="strip_plastic"/>
      <geom name="outer_b" type="box" size="0.00875 0.02 0.0075" pos="-0.01625 0 0.0225" material="strip_plastic"/>
      <geom name="side_a_yp" type="box" size="0.00115 0.008225 0.0075" pos="0.00635 0.011775 0.0225" material="strip_plastic"/>
      <geom name="side_a_yn" type="box" size="0.00115 0.008225 0.0075" pos="0.00635 -0.011775 0.0225" material="strip_plastic"/>
      <geom name="side_b_yp" type="box" size="0.00115 0.008225 0.0075" pos="-0.00635 0.011775 0.0225" material="strip_plastic"/>
      <geom name="side_b_yn" type="box" size="0.00115 0.008225 0.0075" pos="-0.00635 -0.011775 0.0225" material="strip_plastic"/>
      <site name="bottom_a" pos="0.00635 0 0.015" size="0.001"/>
      <site name="bottom_b" pos="-0.00635 0 0.015" size="0.001"/>
      <site name="bottom" pos="0 0 0.015" size="0.001"/>
    </body>
  </worldbody>
</mujoco>
