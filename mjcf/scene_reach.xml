<!--
  Reaching scene: the AUBO i5 (converted from aubo_i5.urdf) on a table at
  z = 0, a mocap target marker and three mocap obstacle slots. Every slot
  holds a sphere and a capsule; the environment poses the slot and hides the
  shape it does not use (rgba alpha 0). Nothing here collides in MuJoCo:
  obstacle distances are computed analytically from the group-3 capsules.
-->
<mujoco model="scene_reach">
  <include file="aubo_i5.xml"/>

  <statistic center="0.3 0 0.4" extent="1.0"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="150" elevation="-20" offwidth="1280" offheight="720"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.32 0.34 0.38" rgb2="0.26 0.28 0.31"
             width="512" height="512" mark="edge" markrgb="0.5 0.5 0.5"/>
    <material name="table" texture="grid" texrepeat="8 8" reflectance="0.05"/>
  </asset>

  <worldbody>
    <light name="key" pos="1.0 -1.0 2.5" dir="-0.4 0.4 -1" directional="true" diffuse="0.7 0.7 0.7"/>
    <geom name="table" type="plane" size="1.5 1.5 0.05" material="table"
          contype="0" conaffinity="0" group="2"/>
    <camera name="front" pos="1.8 -0.6 0.9" xyaxes="0.371 0.928 0 -0.323 0.129 0.936"/>

    <body name="target" mocap="true" pos="0.5 0.0 0.4">
      <geom name="target_sphere" type="sphere" size="0.02" rgba="0.1 0.9 0.2 0.5"
            contype="0" conaffinity="0" group="2"/>
    </body>

    <body name="obstacle_0" mocap="true" pos="0 0 -10">
      <geom name="obstacle_0_sphere" type="sphere" size="0.05" rgba="0.9 0.15 0.1 0.6"
            contype="0" conaffinity="0" group="2"/>
      <geom name="obstacle_0_capsule" type="capsule" size="0.03 0.1" rgba="0.9 0.15 0.1 0"
            contype="0" conaffinity="0" group="2"/>
    </body>
    <body name="obstacle_1" mocap="true" pos="0 0 -10">
      <geom name="obstacle_1_sphere" type="sphere" size="0.05" rgba="0.9 0.15 0.1 0.6"
            contype="0" conaffinity="0" group="2"/>
      <geom name="obstacle_1_capsule" type="capsule" size="0.03 0.1" rgba="0.9 0.15 0.1 0"
            contype="0" conaffinity="0" group="2"/>
    </body>
    <body name="obstacle_2" mocap="true" pos="0 0 -10">
      <geom name="obstacle_2_sphere" type="sphere" size="0.05" rgba="0.9 0.15 0.1 0.6"
            contype="0" conaffinity="0" group="2"/>
      <geom name="obstacle_2_capsule" type="capsule" size="0.03 0.1" rgba="0.9 0.15 0.1 0"
            contype="0" conaffinity="0" group="2"/>
    </body>
  </worldbody>
</mujoco>
