<?xml version="1.0"?>
<!--
  Test arm with UR5e-like dimensions (d1 0.1625, a2 0.425, a3 0.3922,
  d4 0.1333, d5 0.0997, d6 0.0996) written in DH style: joint frames carry
  rpy offsets, axes differ (z, and -y on wrist 2), fixed frames sit at the
  root (inertia frame, side-branch "base") and after the last joint
  (flange -> tool0, 25 mm tool adapter along the wrist-3 axis).
-->
<robot name="ur5e_like">
  <link name="world_mount"/>
  <joint name="mount_joint" type="fixed">
    <parent link="world_mount"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="base_link">
    <visual><origin xyz="0 0 0.04"/><geometry><cylinder radius="0.075" length="0.08"/></geometry></visual>
  </link>
  <joint name="base_frame_joint" type="fixed">
    <parent link="base_link"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
  <link name="base"/>
  <joint name="base_inertia_joint" type="fixed">
    <parent link="base_link"/>
    <child link="base_link_inertia"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
  <link name="base_link_inertia">
    <inertial><mass value="4.0"/><inertia ixx="0.0044" ixy="0" ixz="0" iyy="0.0044" iyz="0" izz="0.0072"/></inertial>
  </link>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link_inertia"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.1625" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="150" velocity="3.14"/>
  </joint>
  <link name="shoulder_link">
    <inertial><origin xyz="0 0 0"/><mass value="3.761"/>
      <inertia ixx="0.01044" ixy="0" ixz="0" iyy="0.01044" iyz="0" izz="0.00677"/></inertial>
    <visual><geometry><cylinder radius="0.06" length="0.15"/></geometry></visual>
    <collision><geometry><cylinder radius="0.065" length="0.15"/></geometry></collision>
  </link>

  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="150" velocity="3.14"/>
  </joint>
  <link name="upper_arm_link">
    <inertial><origin xyz="-0.2125 0 0.138" rpy="0 0 0"/><mass value="8.058"/>
      <inertia ixx="0.0145" ixy="0" ixz="0" iyy="0.1285" iyz="0" izz="0.1285"/></inertial>
    <visual><origin xyz="-0.2125 0 0.138" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.055" length="0.425"/></geometry></visual>
    <collision><origin xyz="-0.2125 0 0.138" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.06" length="0.425"/></geometry></collision>
  </link>

  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" effort="150" velocity="3.14"/>
    <dynamics damping="40" friction="0"/>
  </joint>
  <link name="forearm_link">
    <inertial><origin xyz="-0.196 0 0.007"/><mass value="2.846"/>
      <inertia ixx="0.00356" ixy="0" ixz="0" iyy="0.0382" iyz="0" izz="0.0382"/></inertial>
    <visual><origin xyz="-0.196 0 0.007" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.045" length="0.392"/></geometry></visual>
    <collision><origin xyz="-0.196 0 0.007" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.05" length="0.392"/></geometry></collision>
  </link>

  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.3922 0 0.1333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="28" velocity="3.14"/>
  </joint>
  <link name="wrist_1_link">
    <inertial><origin xyz="0 -0.05 0"/><mass value="1.37"/>
      <inertia ixx="0.001835" ixy="0" ixz="0" iyy="0.001387" iyz="0" izz="0.001835"/></inertial>
    <visual><origin xyz="0 -0.05 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.1"/></geometry></visual>
    <collision><origin xyz="0 -0.05 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1"/></geometry></collision>
  </link>

  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.0997 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.2832" upper="6.2832" effort="28" velocity="3.14"/>
  </joint>
  <link name="wrist_2_link">
    <inertial><origin xyz="0 0 0.05"/><mass value="1.3"/>
      <inertia ixx="0.001741" ixy="0" ixz="0" iyy="0.001741" iyz="0" izz="0.001316"/></inertial>
    <visual><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.04" length="0.1"/></geometry></visual>
    <collision><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.045" length="0.1"/></geometry></collision>
  </link>

  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 0.0996" rpy="0 0 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="28" velocity="3.14"/>
  </joint>
  <link name="wrist_3_link">
    <inertial><origin xyz="0 0 -0.01"/><mass value="0.365"/>
      <inertia ixx="0.000173" ixy="0" ixz="0" iyy="0.000173" iyz="0" izz="0.000292"/></inertial>
    <visual><origin xyz="0 0 -0.01"/><geometry><cylinder radius="0.04" length="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 -0.01"/><geometry><cylinder radius="0.04" length="0.03"/></geometry></collision>
  </link>

  <joint name="flange_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 -1.5707963267948966 -1.5707963267948966"/>
  </joint>
  <link name="flange"/>
  <joint name="tool_joint" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0.025 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
  </joint>
  <link name="tool0"/>
</robot>
