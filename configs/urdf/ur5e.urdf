<?xml version="1.0"?>
<!-- Universal Robots UR5e arm: kinematics, joint limits and link inertials only (no meshes,
     visuals, collisions, transmissions, ros2_control or gazebo tags).

     Derived from Universal Robots' ROS 2 description package (ur_description 2.4.5),
     licensed BSD-3-Clause: see LICENSE-ur5e.txt beside this file for its licence text.
       repository: https://github.com/UniversalRobots/Universal_Robots_ROS2_Description
       commit:     2221ec0f720fb1af99339eb891639b499b62f1da (tag 2.4.5, 2024-10-14)
       files:      config/ur5e/default_kinematics.yaml (joint origins xyz, rpy),
                   config/ur5e/physical_parameters.yaml (masses, centres of mass, inertial
                     rotations, inertia tensors; base inertia from the base cylinder),
                   config/ur5e/joint_limits.yaml (position, velocity, effort limits),
                   urdf/ur_macro.xacro and urdf/inc/ur_common.xacro (how they are placed).
     Every number is the one xacro writes for urdf/ur.urdf.xacro with ur_type:=ur5e and the
     default (uncalibrated) kinematics file, printed as xacro prints it. The limits file's
     "!degrees 360.0" and "!degrees 180.0" are xacro's math.radians of them.

     Frames, as in the xacro: base_link is REP-103 aligned (x forward); the fixed joint
     to base_link_inertia turns about z by pi into the UR controller's base frame (x back),
     in which the UR DH parameters are written, so a DH position (x, y, z) is (-x, -y, z)
     in base_link. base_link_inertia carries the base's (approximate) mass, as the xacro
     does, so that the root link has no inertia. Each joint turns about its child link's z
     axis. The xacro's joint origins reproduce the DH chain d1 0.1625, a2 -0.425, a3 -0.3922,
     d4 0.1333, d5 0.0997, d6 0.0996 (the default file's rpy of 1.570796327 and the 2e-11 m
     z offsets are upstream's and kept). wrist_3_link to flange to tool0 are the xacro's
     fixed ROS-Industrial frames; tool0 is the all-zeros tool frame (z out of the flange).
     Left out of the xacro's output: the world link and base_joint (base_link is the root
     here), and the fixed frames ft_frame and base. -->
<robot name="ur5e">
  <link name="base_link"/>
  <link name="base_link_inertia">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.00443333156" ixy="0.0" ixz="0.0" iyy="0.00443333156" iyz="0.0" izz="0.0072"/>
    </inertial>
  </link>
  <link name="shoulder_link">
    <inertial>
      <origin xyz="0.0 -0.00193 -0.02561" rpy="0 0 0"/>
      <mass value="3.761"/>
      <inertia ixx="0.010267499999999999" ixy="0" ixz="0" iyy="0.010267499999999999" iyz="0" izz="0.00666"/>
    </inertial>
  </link>
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="-0.2125 0.0 0.11336" rpy="0 1.570796326794897 0"/>
      <mass value="8.058"/>
      <inertia ixx="0.13388583541666665" ixy="0" ixz="0" iyy="0.13388583541666665" iyz="0" izz="0.0151074"/>
    </inertial>
  </link>
  <link name="forearm_link">
    <inertial>
      <origin xyz="-0.2422 0.0 0.0265" rpy="0 1.570796326794897 0"/>
      <mass value="2.846"/>
      <inertia ixx="0.03120936758333333" ixy="0" ixz="0" iyy="0.03120936758333333" iyz="0" izz="0.004095"/>
    </inertial>
  </link>
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0.0 -0.01634 -0.0018" rpy="0 0 0"/>
      <mass value="1.37"/>
      <inertia ixx="0.0025599" ixy="0" ixz="0" iyy="0.0025599" iyz="0" izz="0.0021942"/>
    </inertial>
  </link>
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0.0 0.01634 -0.0018" rpy="0 0 0"/>
      <mass value="1.3"/>
      <inertia ixx="0.0025599" ixy="0" ixz="0" iyy="0.0025599" iyz="0" izz="0.0021942"/>
    </inertial>
  </link>
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0.0 0.0 -0.001159" rpy="0 0 0"/>
      <mass value="0.365"/>
      <inertia ixx="9.890414008333333e-05" ixy="0" ixz="0" iyy="9.890414008333333e-05" iyz="0" izz="0.0001321171875"/>
    </inertial>
  </link>
  <link name="flange"/>
  <link name="tool0"/>

  <joint name="base_link-base_link_inertia" type="fixed">
    <parent link="base_link"/>
    <child link="base_link_inertia"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link_inertia"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.1625" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.141592653589793"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.570796327 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.141592653589793"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150.0" velocity="3.141592653589793"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.3922 0 0.1333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.0997 -2.044881182297852e-11" rpy="1.570796327 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0.0996 -2.042830148012698e-11" rpy="1.570796326589793 3.141592653589793 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="wrist_3-flange" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 -1.5707963267948966 -1.5707963267948966"/>
  </joint>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
  </joint>
</robot>
