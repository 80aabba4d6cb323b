<?xml version="1.0"?>
<!--
  AUBO i5, 6-axis collaborative arm, written from the public kinematic
  parameters (d1 = 0.122 base->shoulder, d2 = 0.1215 shoulder offset,
  a2 = 0.408 upper arm, a3 = 0.376 forearm, d5 = 0.1025 / d6 = 0.094 wrist).
  Frame convention: at q = 0 every link frame is parallel to the base frame
  and the arm stands straight up (upper arm, forearm and wrist2 axis along
  +z); the flange faces +y. Joint 1 about z, joints 2-4 about y (pitch),
  joint 5 about z, joint 6 about y. The wrist3 link frame is the flange face.
  Geometry is primitive cylinders; inertias are those of solid cylinders of
  the published link masses.
-->
<robot name="aubo_i5">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.0026" ixy="0" ixz="0" iyy="0.0026" iyz="0" izz="0.0034"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.08"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.08"/></geometry>
    </collision>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.122" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05" upper="3.05" effort="150" velocity="3.14"/>
  </joint>

  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 0.05 0" rpy="0 0 0"/>
      <mass value="1.577"/>
      <inertia ixx="0.00438" ixy="0" ixz="0" iyy="0.00284" iyz="0" izz="0.00438"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.1"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0.06 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0.06 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </collision>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0.1215 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.05" upper="3.05" effort="150" velocity="3.14"/>
  </joint>

  <link name="upper_arm_link">
    <inertial>
      <origin xyz="0 0 0.204" rpy="0 0 0"/>
      <mass value="4.042"/>
      <inertia ixx="0.0586" ixy="0" ixz="0" iyy="0.0586" iyz="0" izz="0.00505"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.204" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.408"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.204" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.408"/></geometry>
    </collision>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="0 0 0.408" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.05" upper="3.05" effort="150" velocity="3.14"/>
  </joint>

  <link name="forearm_link">
    <inertial>
      <origin xyz="0 0 0.188" rpy="0 0 0"/>
      <mass value="2.271"/>
      <inertia ixx="0.02766" ixy="0" ixz="0" iyy="0.02766" iyz="0" izz="0.00182"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.188" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.376"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.188" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.376"/></geometry>
    </collision>
  </link>

  <joint name="joint4" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist1_link"/>
    <origin xyz="0 0 0.376" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.05" upper="3.05" effort="28" velocity="2.6"/>
  </joint>

  <link name="wrist1_link">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.000638" ixy="0" ixz="0" iyy="0.000638" iyz="0" izz="0.0004"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.1025"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.1025"/></geometry>
    </collision>
  </link>

  <joint name="joint5" type="revolute">
    <parent link="wrist1_link"/>
    <child link="wrist2_link"/>
    <origin xyz="0 0 0.1025" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05" upper="3.05" effort="28" velocity="2.6"/>
  </joint>

  <link name="wrist2_link">
    <inertial>
      <origin xyz="0 0.047 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.000568" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.000568"/>
    </inertial>
    <visual>
      <origin xyz="0 0.047 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.094"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0.047 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.094"/></geometry>
    </collision>
  </link>

  <joint name="joint6" type="revolute">
    <parent link="wrist2_link"/>
    <child link="wrist3_link"/>
    <origin xyz="0 0.094 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.05" upper="3.05" effort="28" velocity="2.6"/>
  </joint>

  <link name="wrist3_link">
    <inertial>
      <origin xyz="0 -0.01 0" rpy="0 0 0"/>
      <mass value="0.158"/>
      <inertia ixx="0.0000685" ixy="0" ixz="0" iyy="0.000126" iyz="0" izz="0.0000685"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.01 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.02"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.01 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.02"/></geometry>
    </collision>
  </link>
  <!-- Home pose (MoveIt SRDF-style group_state, read by armjax.urdf):
       elbow bent, flange pointing down, EE ~0.52 m in front at ~0.39 m. -->
  <group_state name="home" group="arm">
    <joint name="joint1" value="0"/>
    <joint name="joint2" value="0.1"/>
    <joint name="joint3" value="1.6"/>
    <joint name="joint4" value="-0.13"/>
    <joint name="joint5" value="-1.5708"/>
    <joint name="joint6" value="0"/>
  </group_state>
</robot>
