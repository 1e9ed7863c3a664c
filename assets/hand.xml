<!-- A floating parallel gripper moved like the xArm's Cartesian controller: three slides and a yaw hinge,
     each tracked by a position actuator. The left finger carries the AnySkin pad, a thin elastomer body on
     six compliant joints (normal and two shear slides, two tilt hinges, a twist hinge): the pad's deflection is what the
     tactile model (vital_jax/envs/tactile.py) turns into magnetometer readings. Held tools are attached to
     the site "tool_mount" on the pad, so every force on a tool passes through the skin (the compliant grasp).
     Armature on the skin joints keeps them stable at the 4.2 ms timestep (see the README, "Physics"). -->
<mujoco model="vital_hand">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="hand_slide">
      <joint type="slide" damping="0" armature="0.5"/>
    </default>
    <default class="skin">
      <joint damping="60" armature="0.3" limited="true"/>
    </default>
    <default class="finger">
      <joint type="slide" damping="2" armature="0.05" range="0 0.03"/>
    </default>
  </default>
  <asset>
    <material name="gripper_metal" rgba="0.72 0.72 0.75 1"/>
    <material name="gripper_dark" rgba="0.15 0.15 0.17 1"/>
    <material name="skin_elastomer" rgba="0.05 0.05 0.05 1"/>
  </asset>
  <worldbody>
    <body name="hand" pos="0 0 0.2" gravcomp="1">
      <joint name="hand_x" class="hand_slide" axis="1 0 0"/>
      <joint name="hand_y" class="hand_slide" axis="0 1 0"/>
      <joint name="hand_z" class="hand_slide" axis="0 0 1"/>
      <joint name="hand_yaw" type="hinge" axis="0 0 1" armature="0.01"/>
      <site name="ee" pos="0 0 0" size="0.003"/>
      <geom name="palm" type="box" size="0.045 0.018 0.012" mass="0.4" material="gripper_dark"/>
      <geom name="camera_mount" type="box" size="0.01 0.012 0.01" pos="-0.052 0 0.004" mass="0.02"
            material="gripper_dark"/>
      <camera name="wrist" pos="-0.058 0 -0.008" xyaxes="0 -1 0 0.8321 0 0.5547" fovy="84"/>
      <body name="left_finger" pos="0 0.005 -0.047" gravcomp="1">
        <joint name="left_finger" class="finger" axis="0 1 0"/>
        <geom name="left_finger" type="box" size="0.009 0.004 0.036" pos="0 0.004 0" mass="0.03"
              material="gripper_metal"/>
        <body name="skin_pad" pos="0 -0.0015 -0.022" gravcomp="1">
          <joint name="skin_normal" class="skin" type="slide" axis="0 1 0" stiffness="3000" range="-0.0025 0.0025"/>
          <joint name="skin_shear_x" class="skin" type="slide" axis="1 0 0" stiffness="2500" range="-0.002 0.002"/>
          <joint name="skin_shear_z" class="skin" type="slide" axis="0 0 1" stiffness="2500" range="-0.002 0.002"/>
          <!-- The tool swinging towards or away from the fingers (about x) is resisted by the opposing finger:
               a stiff hinge. Tilt about z, along the finger, stays soft so that a press near the pad's +x or
               -x edge reads differently from one at its centre. -->
          <joint name="skin_tilt_x" class="skin" type="hinge" axis="1 0 0" stiffness="8" damping="0.03"
                 armature="0.0002" range="-0.12 0.12"/>
          <joint name="skin_tilt_z" class="skin" type="hinge" axis="0 0 1" stiffness="0.8" damping="0.03"
                 armature="0.0002" range="-0.12 0.12"/>
          <!-- A pinch grasp's softest rotation: the tool twists between the pads, about the pad normal. The
               elastomer's torsional stiffness follows from its shear stiffness and the pad's area moment:
               2500 N/m x (18^2 + 22^2) mm^2 / 12 = 0.17 N m/rad. -->
          <joint name="skin_twist" class="skin" type="hinge" axis="0 1 0" stiffness="0.17" damping="0.03"
                 armature="0.0002" range="-0.1 0.1"/>
          <geom name="skin_pad" type="box" size="0.009 0.0015 0.011" mass="0.005" material="skin_elastomer"/>
          <site name="tool_mount" pos="0 -0.0015 0" size="0.002"/>
        </body>
      </body>
      <body name="right_finger" pos="0 -0.005 -0.047" gravcomp="1">
        <joint name="right_finger" class="finger" axis="0 -1 0"/>
        <geom name="right_finger" type="box" size="0.009 0.004 0.036" pos="0 -0.004 0" mass="0.03"
              material="gripper_metal"/>
        <geom name="right_pad" type="box" size="0.009 0.0015 0.011" pos="0 0.0015 -0.022" mass="0.003"
              material="skin_elastomer"/>
      </body>
    </body>
  </worldbody>
  <equality>
    <joint name="finger_mirror" joint1="right_finger" joint2="left_finger" polycoef="0 1 0 0 0"/>
  </equality>
  <actuator>
    <!-- A stiff position servo, like the arm's: 30 kN/m (a 5 N side load moves the hand 0.17 mm), critically
         damped for the hand's ~1 kg with armature; the env's 1.2 mm lead limit caps a blocked press at 36 N. -->
    <position name="hand_x" joint="hand_x" kp="30000" kv="350" ctrlrange="-1 1"/>
    <position name="hand_y" joint="hand_y" kp="30000" kv="350" ctrlrange="-1 1"/>
    <position name="hand_z" joint="hand_z" kp="30000" kv="350" ctrlrange="-1 1"/>
    <position name="hand_yaw" joint="hand_yaw" kp="20" kv="1.0" ctrlrange="-3.2 3.2"/>
    <position name="gripper" joint="left_finger" kp="300" kv="10" ctrlrange="0 0.03"/>
  </actuator>
</mujoco>
