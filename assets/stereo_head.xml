<!--
  fixrl stereo fixation scene (paper Figs. 1, 2; SIII-A).

  World frame: x to the right of the head, y forward (towards the table), z up, metres.
  The head's tilt axis is the line through both optical centres, and each pan axis
  passes through its camera's optical centre, so the optical centres never move:
  this makes the exact inverse kinematics of fixrl.envs.geometry closed-form.
  Joint signs: positive pan turns a camera to the right, positive tilt looks down.
  Objects are added by fixrl.envs.scene.build_model as mocap bodies of the group
  OBJECT_GROUP. Geoms of the group HEAD_GROUP are never drawn by the cameras.
-->
<mujoco model="fixrl_stereo_head">
  <compiler angle="radian"/>
  <option timestep="0.01" gravity="0 0 -9.81"/>

  <visual>
    <!-- no shadows: software rendering is 20x slower with them -->
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="800" offheight="400"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0 0 0"/>
  </visual>

  <asset>
    <texture name="floor_texture" type="2d" builtin="checker" rgb1="0.62 0.6 0.56"
             rgb2="0.42 0.4 0.38" width="256" height="256" mark="edge" markrgb="0.3 0.3 0.3"/>
    <material name="floor_material" texture="floor_texture" texrepeat="6 6" reflectance="0"/>
    <texture name="table_texture" type="2d" builtin="flat" rgb1="0.78 0.72 0.62"
             width="64" height="64"/>
    <material name="table_material" texture="table_texture" rgba="0.8 0.74 0.64 1"/>
    <material name="leg_material" rgba="0.25 0.2 0.16 1"/>
    <material name="wall_material" rgba="0.72 0.74 0.78 1"/>
    <material name="head_material" rgba="0.15 0.15 0.18 1"/>
  </asset>

  <worldbody>
    <light name="ceiling_light" pos="0 0.6 3.0" dir="0 0 -1" directional="true"
           castshadow="false" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <geom name="floor" type="plane" size="4 4 0.1" material="floor_material"/>
    <geom name="back_wall" type="box" pos="0 3.0 1.5" size="4 0.05 1.5" material="wall_material"/>

    <body name="table" pos="0 0.6 0">
      <geom name="table_top" type="box" pos="0 0 0.735" size="0.45 0.35 0.015"
            material="table_material"/>
      <geom name="table_edge_front" type="box" pos="0 -0.35 0.71" size="0.45 0.008 0.025"
            material="leg_material"/>
      <geom name="table_edge_back" type="box" pos="0 0.35 0.71" size="0.45 0.008 0.025"
            material="leg_material"/>
      <geom name="table_leg_front_left" type="box" pos="-0.42 -0.32 0.36" size="0.018 0.018 0.36"
            material="leg_material"/>
      <geom name="table_leg_front_right" type="box" pos="0.42 -0.32 0.36" size="0.018 0.018 0.36"
            material="leg_material"/>
      <geom name="table_leg_back_left" type="box" pos="-0.42 0.32 0.36" size="0.018 0.018 0.36"
            material="leg_material"/>
      <geom name="table_leg_back_right" type="box" pos="0.42 0.32 0.36" size="0.018 0.018 0.36"
            material="leg_material"/>
    </body>

    <!-- fixed platform of the head; its geoms are in group 2, hidden from the cameras -->
    <body name="platform" pos="0 0 1.35">
      <geom name="platform_post" type="cylinder" pos="0 -0.12 -0.68" size="0.03 0.68"
            material="head_material" group="2" contype="0" conaffinity="0"/>
      <body name="tilt_bar" pos="0 0 0">
        <joint name="tilt" type="hinge" axis="-1 0 0" range="0.4363 1.1345" limited="true"/>
        <geom name="tilt_bar_geom" type="box" pos="0 -0.06 0" size="0.09 0.012 0.012"
              material="head_material" group="2" contype="0" conaffinity="0"/>
        <body name="left_eye" pos="-0.05 0 0">
          <joint name="left_pan" type="hinge" axis="0 0 -1" range="-0.6109 0.6109" limited="true"/>
          <geom name="left_eye_housing" type="box" pos="0 -0.04 0" size="0.02 0.02 0.02"
                material="head_material" group="2" contype="0" conaffinity="0"/>
          <camera name="left_camera" pos="0 0 0" xyaxes="1 0 0 0 0 1" fovy="55"/>
        </body>
        <body name="right_eye" pos="0.05 0 0">
          <joint name="right_pan" type="hinge" axis="0 0 -1" range="-0.6109 0.6109" limited="true"/>
          <geom name="right_eye_housing" type="box" pos="0 -0.04 0" size="0.02 0.02 0.02"
                material="head_material" group="2" contype="0" conaffinity="0"/>
          <camera name="right_camera" pos="0 0 0" xyaxes="1 0 0 0 0 1" fovy="55"/>
        </body>
      </body>
    </body>
    <camera name="overview_camera" pos="1.3 -0.9 1.9" xyaxes="0.6 0.8 0 -0.35 0.26 0.9" fovy="50"/>
  </worldbody>
</mujoco>
