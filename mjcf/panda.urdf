<?xml version="1.0"?>
<!--
  Franka Panda-like 7-axis arm, written from public data:
  - kinematics: Franka's modified (Craig) DH table ("Robot and interface
    specifications", Franka Control Interface documentation): d1 = 0.333,
    d3 = 0.316, a3 = 0.0825, a4 = -0.0825, d5 = 0.384, a6 = 0.088,
    flange d = 0.107 m; alpha = 0, -pi/2, pi/2, pi/2, -pi/2, pi/2, pi/2;
  - joint limits (rad): +-2.8973, +-1.7628, +-2.8973, [-3.0718, -0.0698],
    +-2.8973, [-0.0175, 3.7525], +-2.8973; speeds 2.175 (joints 1-4),
    2.61 rad/s (5-7); torques 87 N m (1-4), 12 N m (5-7), same document;
  - masses (4.97, 0.647, 3.23, 3.59, 1.23, 1.67, 0.736 kg), centres of mass
    and inertia tensors: the identified, physically feasible set of Gaz et
    al., "Dynamic identification of the Franka Emika Panda robot with
    retrieval of feasible parameters using penalty-based optimization",
    IEEE RA-L 4(4), 2019 (approximate: no hand), re-expressed in the frames
    below.
  Frame convention: at q = 0 every link frame is parallel to the base frame
  and the arm stands straight up (flange 0.088 m forward at 0.926 m,
  pointing down); the joint axes are the DH z axes. Each link frame sits
  on its joint axis where the link begins (link 1 on top of the base,
  links 2 and 3 at the shoulder, link 5 at the elbow end of the forearm),
  so that the converter's capsule from one frame to the next follows the
  link; moving a frame along its own joint axis changes nothing in the
  kinematics (the flange frame is the DH table's). Links 2, 3 and 5 give
  their capsules (<collision><capsule>): the shoulder housing along joint
  2, the upper arm up to its bend towards the 0.0825 m elbow offset (link
  4's capsule), the forearm from above the elbow to the wrist. Geometry is
  primitive cylinders of approximate Panda housing radii.
-->
<robot name="panda">

  <link name="link0">
    <inertial>
      <origin xyz="-0.041018 -0.00014 0.049974" rpy="0 0 0"/>
      <mass value="0.629769"/>
      <inertia ixx="0.00315" ixy="0.0000008" ixz="0.00015" iyy="0.00388" iyz="0.0000082" izz="0.004285"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.07" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.14"/></geometry>
    </visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="link0"/>
    <child link="link1"/>
    <origin xyz="0 0 0.14" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.003875 0.002081 0.14538" rpy="0 0 0"/>
      <mass value="4.970684"/>
      <inertia ixx="0.70337" ixy="-0.000139" ixz="0.006772" iyy="0.70661" iyz="0.019169" izz="0.009117"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0965" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.193"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.0965" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.193"/></geometry>
    </collision>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.193" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.175"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="-0.003141 0.003495 0.02872" rpy="0 0 0"/>
      <mass value="0.646926"/>
      <inertia ixx="0.007962" ixy="0.010254" ixz="0.003925" iyy="0.025995" iyz="-0.000704" izz="0.02811"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.570796327 1.570796327"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0 0.0585" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.117"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 1.570796327 1.570796327"/>
      <geometry><capsule radius="0.065" length="0.09"/></geometry>
    </collision>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>

  <link name="link3">
    <inertial>
      <origin xyz="0.027518 0.039252 0.249498" rpy="0 0 0"/>
      <mass value="3.228604"/>
      <inertia ixx="0.037242" ixy="-0.004761" ixz="-0.011396" iyy="0.036155" iyz="-0.012805" izz="0.01083"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.167" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1"/></geometry>
    </visual>
    <visual>
      <origin xyz="0.04125 0 0.2665" rpy="0 0.694738276 0"/>
      <geometry><cylinder radius="0.055" length="0.128869"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.1085" rpy="0 0 0"/>
      <geometry><capsule radius="0.06" length="0.217"/></geometry>
    </collision>
  </link>

  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.0825 0 0.316" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.175"/>
  </joint>

  <link name="link4">
    <inertial>
      <origin xyz="-0.05317 -0.027454 0.104419" rpy="0 0 0"/>
      <mass value="3.587895"/>
      <inertia ixx="0.025853" ixy="0.001332" ixz="0.007796" iyy="0.028323" iyz="-0.008641" izz="0.019552"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.570796327 1.570796327"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </visual>
    <visual>
      <origin xyz="-0.04125 0 0.0355" rpy="0 0.860177033 3.141592654"/>
      <geometry><cylinder radius="0.055" length="0.108845"/></geometry>
    </visual>
    <collision>
      <origin xyz="-0.04125 0 0" rpy="0 1.570796327 3.141592654"/>
      <geometry><cylinder radius="0.06" length="0.0825"/></geometry>
    </collision>
  </link>

  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="-0.0825 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
  </joint>

  <link name="link5">
    <inertial>
      <origin xyz="-0.011953 0.041065 0.345563" rpy="0 0 0"/>
      <mass value="1.225946"/>
      <inertia ixx="0.035549" ixy="-0.002117" ixz="-0.004037" iyy="0.029474" iyz="0.000229" izz="0.008627"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.2275" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.313"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.2275" rpy="0 0 0"/>
      <geometry><capsule radius="0.055" length="0.313"/></geometry>
    </collision>
  </link>

  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0.384" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.61"/>
  </joint>

  <link name="link6">
    <inertial>
      <origin xyz="0.060149 0.010517 -0.014117" rpy="0 0 0"/>
      <mass value="1.666555"/>
      <inertia ixx="0.001964" ixy="0.001158" ixz="0.000109" iyy="0.005433" iyz="-0.000341" izz="0.004354"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.570796327 1.570796327"/>
      <geometry><cylinder radius="0.055" length="0.11"/></geometry>
    </visual>
    <visual>
      <origin xyz="0.044 0 0" rpy="0 1.570796327 0"/>
      <geometry><cylinder radius="0.05" length="0.088"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.044 0 0" rpy="0 1.570796327 0"/>
      <geometry><cylinder radius="0.055" length="0.088"/></geometry>
    </collision>
  </link>

  <joint name="joint7" type="revolute">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0.088 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
  </joint>

  <link name="link7">
    <inertial>
      <origin xyz="0.010517 0.004252 -0.061597" rpy="0 0 0"/>
      <mass value="0.735522"/>
      <inertia ixx="0.012516" ixy="0.000428" ixz="0.001196" iyy="0.010027" iyz="-0.000741" izz="0.004815"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.0385" rpy="3.141592654 0 3.141592654"/>
      <geometry><cylinder radius="0.045" length="0.137"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.0535" rpy="3.141592654 0 1.570796327"/>
      <geometry><cylinder radius="0.045" length="0.107"/></geometry>
    </collision>
  </link>

  <joint name="flange_joint" type="fixed">
    <parent link="link7"/>
    <child link="flange"/>
    <origin xyz="0 0 -0.107" rpy="3.141592654 0 0"/>
  </joint>
  <link name="flange"/>
  <!-- Home pose (SRDF-style group_state, read by armjax.urdf): franka_ros's
       "ready" pose (0, -pi/4, 0, -3 pi/4, 0, pi/2, pi/4), flange pointing
       down ~0.31 m in front at ~0.59 m. -->
  <group_state name="home" group="arm">
    <joint name="joint1" value="0"/>
    <joint name="joint2" value="-0.7854"/>
    <joint name="joint3" value="0"/>
    <joint name="joint4" value="-2.3562"/>
    <joint name="joint5" value="0"/>
    <joint name="joint6" value="1.5708"/>
    <joint name="joint7" value="0.7854"/>
  </group_state>
</robot>
