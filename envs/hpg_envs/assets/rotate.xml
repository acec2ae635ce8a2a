<!--
Rotate Suite scene (hpg_envs.rotate). Dollar-sign placeholders are filled with string.Template.
The object sits on a ball joint at (0, 0, 1) with its centre of mass at the pivot; it is actuated by
torques about the world x, y, z axes (site transmission measured in the world-fixed frame "world_frame").
-->
<mujoco model="rotate_suite">
  <include file="./common/skybox.xml"/>
  <include file="./common/visual.xml"/>
  <include file="./common/materials.xml"/>

  <visual>
    <!-- finer tessellation of round primitives keeps symmetric orientations pixel-identical -->
    <quality numslices="$num_slices" numstacks="$num_stacks"/>
  </visual>

  <!-- gravity has no effect on an object held at its centre of mass; set to zero to make it exact -->
  <option timestep="0.01" gravity="0 0 0">
    <flag contact="disable"/>
  </option>

  <worldbody>
    <light name="top_light" pos="0 0 3" dir="0 0 -1" castshadow="true"/>
    <geom name="floor" type="plane" size="1 1 0.1" material="grid"/>
    <camera name="fixed" pos="0 -1.5 2" xyaxes="1 0 0 0 1 1.5"/>
    <site name="world_frame" pos="0 0 0" size="0.01" group="5" rgba="0 0 0 0"/>
    <body name="object" pos="0 0 1">
      <joint name="ball" type="ball" damping="0.05"/>
      <geom name="object" type="$geom_type" size="$geom_size" mass="1" rgba="$rgba"/>
      <site name="object_frame" size="0.01" group="5" rgba="0 0 0 0"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="torque_x" site="object_frame" refsite="world_frame" gear="0 0 0 0.1 0 0" ctrlrange="-1 1" ctrllimited="true"/>
    <motor name="torque_y" site="object_frame" refsite="world_frame" gear="0 0 0 0 0.1 0" ctrlrange="-1 1" ctrllimited="true"/>
    <motor name="torque_z" site="object_frame" refsite="world_frame" gear="0 0 0 0 0 0.1" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
</mujoco>
