<!-- Canonical training scene: a green mat on the table and a green backdrop (a green screen).
     Units: metres, kilograms, seconds. The table top is the plane z = 0. -->
<mujoco model="vital_scene">
  <compiler angle="radian" autolimits="true"/>
  <!-- 240 Hz with contact time constants near the timestep (refsafe off): a tool pressed into a wall by the
       controller's 36 N sinks about 0.1 mm, as rigid plastic and metal parts do, not the millimetre a 120 Hz
       step with the default 20 ms time constant allows (README, "Physics"). -->
  <option timestep="0.0041666667" integrator="implicitfast" cone="pyramidal" iterations="4"
          ls_iterations="50" gravity="0 0 -9.81">
    <flag eulerdamp="disable" refsafe="disable"/>
  </option>
  <visual>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45"/>
  </visual>
  <default>
    <!-- Collisions are opt-in: every task lists its contact pairs explicitly (see vital_jax/envs/world.py). -->
    <geom contype="0" conaffinity="0" condim="3" friction="0.8 0.005 0.0001" solref="0.02 1"/>
  </default>
  <asset>
    <material name="green_mat" rgba="0.12 0.62 0.20 1"/>
    <material name="green_backdrop" rgba="0.10 0.58 0.18 1"/>
    <material name="table_wood" rgba="0.55 0.42 0.30 1"/>
  </asset>
  <worldbody>
    <!-- The key light hangs from a mocap body so that a setting can turn it per world (changed lighting). -->
    <body name="light_rig" mocap="true">
      <light name="key_light" pos="0.1 -0.3 0.8" dir="-0.1 0.3 -0.8" directional="true" diffuse="0.6 0.6 0.6"/>
    </body>
    <!-- A fixed third-person RGB-D camera (a RealSense on a tripod), looking at the table from the front. -->
    <camera name="third_person" pos="0 -0.75 0.75" xyaxes="1 0 0 0 0.7071 0.7071" fovy="55"/>
    <geom name="table" type="box" size="0.7 0.7 0.02" pos="0 0 -0.0205" material="table_wood"/>
    <geom name="green_mat" type="box" size="0.4 0.4 0.0005" pos="0 0 -0.0005" material="green_mat"/>
    <geom name="backdrop" type="box" size="0.005 0.6 0.5" pos="0.4 0 0.5" material="green_backdrop"/>
  </worldbody>
</mujoco>
