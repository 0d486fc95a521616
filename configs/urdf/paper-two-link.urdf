<?xml version="1.0"?>
<!-- The paper's two-link arm (shared/MODEL.md) as a URDF: point masses m1 = 2 kg at the
     elbow and m2 = 1 kg at the end effector, l1 = l2 = 1 m. The arm moves in the x-z plane
     (URDF's gravity is along -z), both joints about -y, so the paper's (x, y) is (x, z) here
     and q1 is measured from the horizontal x axis. The paper's g is 10 m/s^2, URDF's 9.81:
     nerve-model's test sets 10. -->
<robot name="paper_two_link">
  <link name="base"/>
  <link name="link1">
    <inertial>
      <origin xyz="1 0 0"/>
      <mass value="2"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="1 0 0"/>
      <mass value="1"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <link name="tip"/>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="300" velocity="10"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="200" velocity="10"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="1 0 0"/>
  </joint>
</robot>
