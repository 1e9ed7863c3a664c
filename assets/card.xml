<!-- A payment card (85.6 x 54 x 0.76 mm), attached to the skin pad's "tool_mount" and hanging below the
     fingers, its face across the fingers' closing axis. The magnetic stripe runs along the card's long edge,
     its centre line 6 mm above the lower edge, on the card's +y face (the skin pad's side): the face that
     looks at the reader's head (card_reader.xml, in the slot's +y wall) when the hand's yaw is 0. -->
<mujoco model="card">
  <asset>
    <material name="card_plastic" rgba="0.15 0.35 0.7 1"/>
    <material name="stripe" rgba="0.05 0.05 0.05 1"/>
  </asset>
  <worldbody>
    <body name="card" pos="0 -0.00038 -0.018">
      <geom name="card" type="box" size="0.0428 0.00038 0.027" mass="0.005" material="card_plastic"
            friction="0.2 0.005 0.0001"/>
      <geom name="stripe" type="box" size="0.0428 0.0001 0.003" pos="0 0.0003 -0.021" material="stripe"
            contype="0" conaffinity="0" mass="0"/>
      <site name="stripe" pos="0 0 -0.021" size="0.001"/>
      <site name="edge" pos="0 0 -0.027" size="0.001"/>
    </body>
  </worldbody>
</mujoco>
