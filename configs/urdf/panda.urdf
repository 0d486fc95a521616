<?xml version="1.0"?>
<!-- Franka Emika Panda arm (Franka's "FER", Franka Emika Robot, as franka_description now
     names the Panda) as a seven-joint arm with the Franka Hand fixed to its flange and the
     two fingers fixed closed: kinematics, joint limits, joint damping and friction, and link
     inertials only (no meshes, visuals, collisions, safety controllers, ros2_control or
     gazebo tags).

     Derived from Franka Robotics' ROS 2 description package franka_description, licensed
     Apache-2.0 (package.xml: "Apache 2.0"): see LICENSE-panda.txt beside this file for the
     repository's LICENSE and NOTICE files, verbatim.
       repository: https://github.com/frankaemika/franka_description
       commit:     b299b39d9692bfae795184df32a98ce7778d56af (2025-03-21; package.xml 0.4.0,
                   with the CHANGELOG's pending "fix: hand inertials fixed", 0b5034bc)
       files:      robots/fer/kinematics.yaml (joint origins xyz, rpy of joint1..joint8),
                   robots/fer/joint_limits.yaml (position, velocity and effort limits),
                   robots/fer/dynamics.yaml (joint damping and friction),
                   robots/fer/inertials.yaml (link0..link7: masses, centres of mass,
                     inertia tensors),
                   end_effectors/franka_hand/inertials.yaml (hand, leftfinger, rightfinger),
                   end_effectors/franka_hand/franka_hand_arguments.xacro (hand mounting
                     xyz_ee 0 0 0, rpy_ee 0 0 -pi/4; TCP tcp_xyz 0 0 0.1034, tcp_rpy 0 0 0),
                   end_effectors/common/franka_hand.xacro (hand_tcp frame, finger joint
                     origins 0 0 0.0584, the right finger turned pi about z),
                   robots/fer/fer.urdf.xacro, robots/common/franka_robot.xacro,
                   robots/common/franka_arm.xacro, robots/common/utils.xacro and
                   end_effectors/common/utils.xacro (how they are placed).
     Every number is the one xacro (2.1.1) writes for robots/fer/fer.urdf.xacro with its
     default arguments (hand true, ee_id franka_hand), printed as xacro prints it (the yaml
     origins as strings, the other yaml numbers as Python floats, -pi/4 and pi expanded).

     Changed from xacro's output: the fer_ prefix is panda_; panda_link0 is the root (the
     xacro's empty "base" link and fer_base_joint are left out); the two prismatic finger
     joints are fixed at 0 (fingers closed, their lower limit), their axis, limit, mimic and
     dynamics left out, so the fingers' inertials are merged into the hand by the fixed
     joints; of dynamics.yaml only damping and friction are kept (D, K, mu_coulomb and
     mu_viscous are no URDF attributes); safety_controller tags are left out.

     Inertials: Franka's own (franka_description); they differ from the identified values
     (Gaz et al., 2019) in franka_ros's franka_description/robots/common/inertial.yaml,
     which example-robot-data's panda.urdf carries. panda_link0's inertial is Franka's and
     is kept; on a fixed base it carries nothing. Upstream's link4 inertia tensor
     violates the triangle inequality (principal moments 0.00368, 0.00796, 0.01274 kg m^2);
     it is kept as given (the arm's mass matrix is still positive definite). The joint
     damping (0.003) and friction (0.2) are the values Franka gives for simulation; they
     are not identified friction.

     Frames, as in the xacro: every joint turns about its child link's z axis, and the
     joint origins are Franka's modified (Craig) DH parameters a = 0 0 0 0.0825 -0.0825 0
     0.088, d = 0.333 0 0.316 0 0.384 0 0, alpha = 0 -pi/2 pi/2 pi/2 -pi/2 pi/2 pi/2,
     written as xyz and rpy. panda_link8 is the flange (0.107 along link7's z); panda_hand
     is turned -pi/4 about the flange's z; panda_hand_tcp is Franka's TCP, 0.1034 along the
     hand's z. -->
<robot name="panda">
  <link name="panda_link0">
    <inertial>
      <origin xyz="-0.0172 0.0004 0.0745" rpy="0 0 0"/>
      <mass value="2.3966"/>
      <inertia ixx="0.009" ixy="0.0" ixz="0.002" iyy="0.0115" iyz="0.0" izz="0.0085"/>
    </inertial>
  </link>
  <link name="panda_link1">
    <inertial>
      <origin xyz="0.00033 -0.02204 -0.04762" rpy="0 0 0"/>
      <mass value="2.7907"/>
      <inertia ixx="0.01564782655" ixy="5.31236e-06" ixz="-3.676721e-05" iyy="0.01439883526" iyz="-0.00248480843" izz="0.00500443991"/>
    </inertial>
  </link>
  <joint name="panda_joint1" type="revolute">
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <parent link="panda_link0"/>
    <child link="panda_link1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87.0" velocity="2.175"/>
    <dynamics damping="0.003" friction="0.2"/>
  </joint>
  <link name="panda_link2">
    <inertial>
      <origin xyz="0.00038 -0.09211 0.01908" rpy="0 0 0"/>
      <mass value="2.542"/>
      <inertia ixx="0.01662427728" ixy="3.086077e-05" ixz="8.3594e-06" iyy="0.00462501261" iyz="0.0035589983" izz="0.01545124526"/>
    </inertial>
  </link>
  <joint name="panda_joint2" type="revolute">
    <origin xyz="0 0 0" rpy="-1.570796326794897 0 0"/>
    <parent link="panda_link1"/>
    <child link="panda_link2"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" effort="87.0" velocity="2.175"/>
    <dynamics damping="0.003" friction="0.2"/>
  </joint>
  <link name="panda_link3">
    <inertial>
      <origin xyz="0.05152 0.01696 -0.02971" rpy="0 0 0"/>
      <mass value="2.2513"/>
      <inertia ixx="0.00631741992" ixy="0.00097309955" ixz="0.00292525834" iyy="0.00866285493" iyz="0.00093469224" izz="0.00657804051"/>
    </inertial>
  </link>
  <joint name="panda_joint3" type="revolute">
    <origin xyz="0 -0.316 0" rpy="1.570796326794897 0 0"/>
    <parent link="panda_link2"/>
    <child link="panda_link3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87.0" velocity="2.175"/>
    <dynamics damping="0.003" friction="0.2"/>
  </joint>
  <link name="panda_link4">
    <inertial>
      <origin xyz="-0.05113 0.05825 0.01698" rpy="0 0 0"/>
      <mass value="2.2037"/>
      <inertia ixx="0.00784585566" ixy="-0.00339591957" ixz="0.00158704074" iyy="0.00649543136" iyz="-0.00181477884" izz="0.01003079917"/>
    </inertial>
  </link>
  <joint name="panda_joint4" type="revolute">
    <origin xyz="0.0825 0 0" rpy="1.570796326794897 0 0"/>
    <parent link="panda_link3"/>
    <child link="panda_link4"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87.0" velocity="2.175"/>
    <dynamics damping="0.003" friction="0.2"/>
  </joint>
  <link name="panda_link5">
    <inertial>
      <origin xyz="-0.00005 0.03730 -0.09280" rpy="0 0 0"/>
      <mass value="2.2855"/>
      <inertia ixx="0.02297014781" ixy="-9.49345e-06" ixz="-2.063156e-05" iyy="0.02095060919" iyz="0.00382345782" izz="0.00430606551"/>
    </inertial>
  </link>
  <joint name="panda_joint5" type="revolute">
    <origin xyz="-0.0825 0.384 0" rpy="-1.570796326794897 0 0"/>
    <parent link="panda_link4"/>
    <child link="panda_link5"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12.0" velocity="2.61"/>
    <dynamics damping="0.003" friction="0.2"/>
  </joint>
  <link name="panda_link6">
    <inertial>
      <origin xyz="0.06572 -0.00371 0.00153" rpy="0 0 0"/>
      <mass value="1.353"/>
      <inertia ixx="0.00087964522" ixy="-0.00021487814" ixz="-0.00011911662" iyy="0.00277796968" iyz="1.274322e-05" izz="0.00286701969"/>
    </inertial>
  </link>
  <joint name="panda_joint6" type="revolute">
    <origin xyz="0 0 0" rpy="1.570796326794897 0 0"/>
    <parent link="panda_link5"/>
    <child link="panda_link6"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" effort="12.0" velocity="2.61"/>
    <dynamics damping="0.003" friction="0.2"/>
  </joint>
  <link name="panda_link7">
    <inertial>
      <origin xyz="0.00089 -0.00044 0.05491" rpy="0 0 0"/>
      <mass value="0.35973"/>
      <inertia ixx="0.00019541063" ixy="1.65231e-06" ixz="1.48826e-06" iyy="0.00019210361" iyz="-1.31132e-06" izz="0.00017936256"/>
    </inertial>
  </link>
  <joint name="panda_joint7" type="revolute">
    <origin xyz="0.088 0 0" rpy="1.570796326794897 0 0"/>
    <parent link="panda_link6"/>
    <child link="panda_link7"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12.0" velocity="2.61"/>
    <dynamics damping="0.003" friction="0.2"/>
  </joint>
  <link name="panda_link8"/>
  <joint name="panda_joint8" type="fixed">
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
    <parent link="panda_link7"/>
    <child link="panda_link8"/>
  </joint>
  <link name="panda_hand">
    <inertial>
      <origin xyz="-0.0000376 0.0119128 0.0207260" rpy="0 0 0"/>
      <mass value="0.6544"/>
      <inertia ixx="0.00186" ixy="0.0" ixz="0.0" iyy="0.0003" iyz="-2e-05" izz="0.00174"/>
    </inertial>
  </link>
  <joint name="panda_hand_joint" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 -0.7853981633974483"/>
    <parent link="panda_link8"/>
    <child link="panda_hand"/>
  </joint>
  <link name="panda_hand_tcp"/>
  <joint name="panda_hand_tcp_joint" type="fixed">
    <origin xyz="0 0 0.1034" rpy="0 0 0"/>
    <parent link="panda_hand"/>
    <child link="panda_hand_tcp"/>
  </joint>
  <link name="panda_leftfinger">
    <inertial>
      <origin xyz="0 0.0152850 0.0219675" rpy="0 0 0"/>
      <mass value="0.0291"/>
      <inertia ixx="8.49e-06" ixy="0.0" ixz="0.0" iyy="8.53e-06" iyz="-1.06e-06" izz="1.77e-06"/>
    </inertial>
  </link>
  <joint name="panda_finger_joint1" type="fixed">
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <parent link="panda_hand"/>
    <child link="panda_leftfinger"/>
  </joint>
  <link name="panda_rightfinger">
    <inertial>
      <origin xyz="0 0.0152850 0.0219675" rpy="0 0 0"/>
      <mass value="0.0291"/>
      <inertia ixx="8.49e-06" ixy="0.0" ixz="0.0" iyy="8.53e-06" iyz="-1.06e-06" izz="1.77e-06"/>
    </inertial>
  </link>
  <joint name="panda_finger_joint2" type="fixed">
    <origin xyz="0 0 0.0584" rpy="0 0 3.141592653589793"/>
    <parent link="panda_hand"/>
    <child link="panda_rightfinger"/>
  </joint>
</robot>
