<!-- USB-A plug, attached to the skin pad's site "tool_mount" (frame: the pad's inner face, y towards the
     other finger). Metal part 12.0 x 4.5 x 12 mm; the port (usb_port.xml) is 12.8 x 5.3 mm: 0.4 mm clearance
     per side. -->
<mujoco model="usb_plug">
  <asset>
    <material name="plug_plastic" rgba="0.12 0.22 0.75 1"/>
    <material name="plug_metal" rgba="0.85 0.85 0.88 1"/>
  </asset>
  <worldbody>
    <body name="plug" pos="0 -0.004 -0.006">
      <geom name="plastic" type="box" size="0.008 0.004 0.012" mass="0.006" material="plug_plastic"/>
      <geom name="metal" type="box" size="0.006 0.00225 0.006" pos="0 0 -0.018" mass="0.002"
            material="plug_metal" priority="1" friction="0.3 0.005 0.0001"/>
      <site name="tip" pos="0 0 -0.024" size="0.0015"/>
    </body>
  </worldbody>
</mujoco>
