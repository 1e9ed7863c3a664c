<!-- A swipe card reader on the table: a 1.5 mm wide, 19 mm deep slot running along x through a 14 cm long
     case (0.37 mm clearance per side for a 0.76 mm card); the read head sits in the slot's +y wall at x = 0,
     flush with it, its read zone 4 to 11 mm above the slot floor (the stripe's centre line is 6 mm above the
     card's edge).
     Two bodies, as the insertion targets (usb_port.xml). "reader" (the target, first) is the slot module: the
     two walls of the slot and the head, whose place across the case varies from unit to unit (a reset shifts
     it by up to 3 mm in y, Task.target_jitter; never along the slot or in yaw: a 140 mm slot turned by more
     than 0.01 rad would not pass a card at all). "case" is the fixed housing: the base, whose top is the slot
     floor, and two side frames level with the module's walls and of the same plastic, so that the module's
     edges are hidden: the case's outline (152 x 40 mm) says where the reader is, not where its slot is. The
     module's walls run under the frames at every jitter and stay inside the outline (tests/test_tasks.py);
     both ends of the slot are open, flush with the case's ends.
     Frames: each body's origin on the table, below the slot's centre line at the head (reader) or the case's
     centre (case). -->
<mujoco model="card_reader">
  <asset>
    <material name="reader_body" rgba="0.2 0.2 0.22 1"/>
    <material name="reader_head" rgba="0.75 0.2 0.2 1"/>
  </asset>
  <worldbody>
    <body name="reader">
      <geom name="wall_yp" type="box" size="0.076 0.005 0.0095" pos="0 0.00575 0.0175" material="reader_body"/>
      <geom name="wall_yn" type="box" size="0.076 0.005 0.0095" pos="0 -0.00575 0.0175" material="reader_body"/>
      <geom name="head" type="box" size="0.004 0.001 0.0035" pos="0 0.00175 0.0155" material="reader_head"
            contype="0" conaffinity="0"/>
      <site name="head" pos="0 0 0.0155" size="0.001"/>
      <site name="slot_floor" pos="0 0 0.008" size="0.001"/>
    </body>
    <body name="case">
      <geom name="base" type="box" size="0.076 0.02 0.004" pos="0 0 0.004" material="reader_body"/>
      <geom name="frame_yp" type="box" size="0.076 0.007 0.0095" pos="0 0.013 0.0175" material="reader_body"/>
      <geom name="frame_yn" type="box" size="0.076 0.007 0.0095" pos="0 -0.013 0.0175" material="reader_body"/>
    </body>
  </worldbody>
</mujoco>
