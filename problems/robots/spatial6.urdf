<?xml version="1.0"?>
<!--
spatial6 - spacecraft with a 6-DOF arm at the scale of ETS-VII (NASDA's
Engineering Test Satellite VII, 1997-99; Dubowsky & Papadopoulos 1993 Fig. 1a).
Public figures for ETS-VII: chaser satellite about 2.5 t, a 6-DOF arm about 2 m
long of roughly 150 kg.  We use round numbers of that scale (ours, not NASDA's
mass properties):
  base : 2.5 m x 2.0 m x 2.0 m box, m0 = 2500 kg,
         I = m0/12 diag(b^2+c^2, a^2+c^2, a^2+b^2) = (1666.7, 2135.4, 2135.4) kg m^2;
         the arm is mounted at (0.5, 0, 1.0) m on the +z face.
  joints (axes in the parent frame): z, y, y, z, y, z  (yaw, shoulder pitch,
         elbow pitch, wrist yaw, wrist pitch, tool roll)
  links (length along local z, mass): 0.15 m 20 kg, 0.85 m 45 kg, 0.85 m 40 kg,
         0.05 m 10 kg, 0.05 m 10 kg, 0.10 m 10 kg  -> 2.05 m and 135 kg of arm;
         each a cylinder of radius 0.05 m with its CM at mid-length.
  ee   : frame at the tip of link6.
Root joint: free-flyer. Joint limits +-170 deg, 50 N m, 1 rad/s.
-->
<robot name="spatial6">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2500"/>
      <inertia ixx="1666.67" ixy="0" ixz="0" iyy="2135.42" iyz="0" izz="2135.42"/>
    </inertial>
  </link>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <mass value="20"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.025"/>
    </inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0.5 0 1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96706" upper="2.96706" effort="50" velocity="1"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0 0 0.425" rpy="0 0 0"/>
      <mass value="45"/>
      <inertia ixx="2.7375" ixy="0" ixz="0" iyy="2.7375" iyz="0" izz="0.05625"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.15" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.96706" upper="2.96706" effort="50" velocity="1"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0 0 0.425" rpy="0 0 0"/>
      <mass value="40"/>
      <inertia ixx="2.43333" ixy="0" ixz="0" iyy="2.43333" iyz="0" izz="0.05"/>
    </inertial>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0 0 0.85" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.96706" upper="2.96706" effort="50" velocity="1"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <mass value="10"/>
      <inertia ixx="0.00833333" ixy="0" ixz="0" iyy="0.00833333" iyz="0" izz="0.0125"/>
    </inertial>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="0 0 0.85" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96706" upper="2.96706" effort="50" velocity="1"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <mass value="10"/>
      <inertia ixx="0.00833333" ixy="0" ixz="0" iyy="0.00833333" iyz="0" izz="0.0125"/>
    </inertial>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/><child link="link5"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.96706" upper="2.96706" effort="50" velocity="1"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="10"/>
      <inertia ixx="0.0145833" ixy="0" ixz="0" iyy="0.0145833" iyz="0" izz="0.0125"/>
    </inertial>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/><child link="link6"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96706" upper="2.96706" effort="50" velocity="1"/>
  </joint>
  <link name="ee"/>
  <joint name="ee_joint" type="fixed">
    <parent link="link6"/><child link="ee"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
  </joint>
</robot>
