<!-- A USB hub lying on the table with its port facing up. The port is a 12.8 x 5.3 mm hole, 12 mm deep,
     built from four wall boxes and the hub body below it. Frame: the hub's centre on the table. -->
<mujoco model="usb_port">
  <asset>
    <material name="hub_plastic" rgba="0.18 0.18 0.2 1"/>
    <material name="port_metal" rgba="0.6 0.6 0.62 1"/>
  </asset>
  <worldbody>
    <body name="port">
      <geom name="hub_base" type="box" size="0.03 0.016 0.0065" pos="0 0 0.0065" material="hub_plastic"/>
      <geom name="wall_xp" type="box" size="0.0118 0.016 0.006" pos="0.0182 0 0.019" material="hub_plastic"/>
      <geom name="wall_xn" type="box" size="0.0118 0.016 0.006" pos="-0.0182 0 0.019" material="hub_plastic"/>
      <geom name="wall_yp" type="box" size="0.0064 0.006675 0.006" pos="0 0.009325 0.019" material="port_metal"/>
      <geom name="wall_yn" type="box" size="0.0064 0.006675 0.006" pos="0 -0.009325 0.019" material="port_metal"/>
      <site name="port_bottom" pos="0 0 0.013" size="0.0015"/>
      <site name="port_entrance" pos="0 0 0.025" size="0.0015"/>
    </body>
  </worldbody>
</mujoco>
