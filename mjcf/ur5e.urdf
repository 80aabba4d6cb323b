<?xml version="1.0"?>
<!--
  UR5e-like 6-axis arm, written from Universal Robots' public data:
  - kinematics: the UR5e DH table of Universal Robots' article "DH
    parameters for calculations of kinematics and dynamics" (standard DH:
    d1 = 0.1625, a2 = -0.425, a3 = -0.3922, d4 = 0.1333, d5 = 0.0997,
    d6 = 0.0996 m; alpha = pi/2, 0, 0, pi/2, -pi/2, 0), with the base turned
    by pi about z as in ur_description (x forward);
  - masses (3.761, 8.058, 2.846, 1.37, 1.3, 0.365 kg) and centres of mass
    from the same article, inertia tensors from Universal_Robots_ROS2_
    Description config/ur5e/physical_parameters.yaml, all re-expressed in
    the frames below;
  - joint limits, speeds and torques from its config/ur5e/joint_limits.yaml
    (UR5e User Manual): +-2 pi (elbow +-pi, as ur_description limits it),
    pi rad/s every joint, 150 N m (base, shoulder, elbow), 28 N m (wrists).
  Frame convention: at q = 0 every link frame is parallel to the base frame
  and the arm lies stretched along +x at the shoulder height; the joint
  axes are the DH z axes. Each link frame sits on its joint axis where the
  link begins (the upper arm's 0.138 m out along the shoulder axis, the
  elbow's and wrist 1's in the forearm's plane, 0.007 m), so that the
  converter's capsule from one frame to the next follows the link; moving a
  frame along its own joint axis changes nothing in the kinematics (tool0
  is the DH table's flange frame, z out of the flange). The upper arm gives
  its capsule (<collision><capsule>): its frame-to-frame segment would cut
  across the elbow's 0.131 m offset to the forearm's plane. Geometry is
  primitive cylinders of approximate UR5e housing radii.
-->
<robot name="ur5e">

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.0044" ixy="0" ixz="0" iyy="0.0044" iyz="0" izz="0.0072"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.04625" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.0925"/></geometry>
    </visual>
  </link>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.1625" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="150" velocity="3.1416"/>
  </joint>

  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 0.00193 -0.02561" rpy="0 0 0"/>
      <mass value="3.761"/>
      <inertia ixx="0.0070021" ixy="0.0000105" ixz="-0.0000007" iyy="0.0065729" iyz="0.0004999" izz="0.0064809"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.005" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.13"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0.039 0" rpy="0 1.570796327 1.570796327"/>
      <geometry><cylinder radius="0.06" length="0.078"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0.069 0" rpy="0 1.570796327 1.570796327"/>
      <geometry><cylinder radius="0.065" length="0.138"/></geometry>
    </collision>
  </link>

  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0.138 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.2832" upper="6.2832" effort="150" velocity="3.1416"/>
  </joint>

  <link name="upper_arm_link">
    <inertial>
      <origin xyz="0.2125 -0.02464 0" rpy="0 0 0"/>
      <mass value="8.058"/>
      <inertia ixx="0.0150589" ixy="-0.0000056" ixz="0.000054" iyy="0.3324721" iyz="-0.0000018" izz="0.3338809"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.570796327 1.570796327"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </visual>
    <visual>
      <origin xyz="0.2125 0 0" rpy="0 1.570796327 0"/>
      <geometry><cylinder radius="0.045" length="0.425"/></geometry>
    </visual>
    <visual>
      <origin xyz="0.425 0 0" rpy="0 1.570796327 1.570796327"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.2125 0 0" rpy="0 1.570796327 0"/>
      <geometry><capsule radius="0.06" length="0.425"/></geometry>
    </collision>
  </link>

  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="0.425 -0.131 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" effort="150" velocity="3.1416"/>
  </joint>

  <link name="forearm_link">
    <inertial>
      <origin xyz="0.2422 0.0195 0" rpy="0 0 0"/>
      <mass value="2.846"/>
      <inertia ixx="0.0039963" ixy="-0.0013727" ixz="0.0000136" iyy="0.0784851" iyz="-0.0000066" izz="0.0787925"/>
    </inertial>
    <visual>
      <origin xyz="0 0.0155 0" rpy="0 1.570796327 1.570796327"/>
      <geometry><cylinder radius="0.05" length="0.131"/></geometry>
    </visual>
    <visual>
      <origin xyz="0.1961 0 0" rpy="0 1.570796327 0"/>
      <geometry><cylinder radius="0.038" length="0.3922"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.1961 0 0" rpy="0 1.570796327 0"/>
      <geometry><cylinder radius="0.055" length="0.3922"/></geometry>
    </collision>
  </link>

  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="0.3922 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.2832" upper="6.2832" effort="28" velocity="3.1416"/>
  </joint>

  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 0.1245 -0.01634" rpy="0 0 0"/>
      <mass value="1.37"/>
      <inertia ixx="0.0016549" ixy="0.0000028" ixz="-0.0000044" iyy="0.0013596" iyz="-0.0001016" izz="0.0012628"/>
    </inertial>
    <visual>
      <origin xyz="0 0.01815 0" rpy="0 1.570796327 1.570796327"/>
      <geometry><cylinder radius="0.045" length="0.1263"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0.06315 0" rpy="0 1.570796327 1.570796327"/>
      <geometry><cylinder radius="0.045" length="0.1263"/></geometry>
    </collision>
  </link>

  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0.1263 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-6.2832" upper="6.2832" effort="28" velocity="3.1416"/>
  </joint>

  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0.01634 -0.0979" rpy="0 0 0"/>
      <mass value="1.3"/>
      <inertia ixx="0.0013562" ixy="-0.0000044" ixz="0.0000027" iyy="0.0009661" iyz="-0.0000505" izz="0.0012783"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.00485" rpy="3.141592654 0 3.141592654"/>
      <geometry><cylinder radius="0.045" length="0.0997"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.04985" rpy="3.141592654 0 3.141592654"/>
      <geometry><cylinder radius="0.045" length="0.0997"/></geometry>
    </collision>
  </link>

  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 -0.0997" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.2832" upper="6.2832" effort="28" velocity="3.1416"/>
  </joint>

  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0.098441 0" rpy="0 0 0"/>
      <mass value="0.365"/>
      <inertia ixx="0.0001869" ixy="0.0000002" ixz="-0.0000001" iyy="0.0002576" iyz="-0.0000009" izz="0.0001891"/>
    </inertial>
    <visual>
      <origin xyz="0 0.0273 0" rpy="0 1.570796327 1.570796327"/>
      <geometry><cylinder radius="0.045" length="0.1446"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0.0498 0" rpy="0 1.570796327 1.570796327"/>
      <geometry><cylinder radius="0.045" length="0.0996"/></geometry>
    </collision>
  </link>

  <joint name="tool0_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
    <origin xyz="0 0.0996 0" rpy="1.570796327 0 3.141592654"/>
  </joint>
  <link name="tool0"/>
  <!-- Home pose (SRDF-style group_state, read by armjax.urdf): upper arm
       raised, elbow bent, flange pointing down, tool0 ~0.50 m in front
       at ~0.35 m. -->
  <group_state name="home" group="arm">
    <joint name="shoulder_pan_joint" value="0"/>
    <joint name="shoulder_lift_joint" value="-1.5"/>
    <joint name="elbow_joint" value="1.85"/>
    <joint name="wrist_1_joint" value="-1.92"/>
    <joint name="wrist_2_joint" value="-1.5708"/>
    <joint name="wrist_3_joint" value="0"/>
  </group_state>
</robot>
