<!-- A swipe card reader on the table: a 1.5 mm wide, 19 mm deep slot running along x through a 14 cm long
     body (0.37 mm clearance per side for a 0.76 mm card); the read head sits in the slot wall at x = 0, its
     read zone 4 to 11 mm above the slot floor (the stripe's centre line is 6 mm above the card's edge). Frame: the reader's centre on the table. -->
<mujoco model="card_reader">
  <asset>
    <material name="reader_body" rgba="0.2 0.2 0.22 1"/>
    <material name="reader_head" rgba="0.75 0.2 0.2 1"/>
  </asset>
  <worldbody>
    <body name="reader">
      <geom name="base" type="box" size="0.07 0.02 0.004" pos="0 0 0.004" material="reader_body"/>
      <geom name="wall_yp" type="box" size="0.07 0.009625 0.0095" pos="0 0.010375 0.0175" material="reader_body"/>
      <geom name="wall_yn" type="box" size="0.07 0.009625 0.0095" pos="0 -0.010375 0.0175" material="reader_body"/>
      <geom name="head" type="box" size="0.004 0.001 0.0035" pos="0 0.0016 0.0155" material="reader_head"
            contype="0" conaffinity="0"/>
      <site name="head" pos="0 0 0.0155" size="0.001"/>
      <site name="slot_floor" pos="0 0 0.008" size="0.001"/>
    </body>
  </worldbody>
</mujoco>
