<?xml version="1.0"?>
<!--
spatial7 - spacecraft with a 7-DOF redundant arm (SRS layout: shoulder z-y-z,
elbow y, wrist z-y-z), on a small servicer so that the arm disturbs the base
noticeably.  Parameters are ours:
  base : 1.2 m cube, m0 = 400 kg, I = m0 (2 * 1.2^2)/12 = 96 kg m^2 about each axis;
         the arm is mounted at (0.3, 0, 0.6) m on the +z face.
  joints: z, y, z, y, z, y, z
  links (length along local z, mass): 0.10 m 8 kg, 0.10 m 8 kg, 0.70 m 12 kg,
         0.10 m 6 kg, 0.70 m 10 kg, 0.05 m 4 kg, 0.15 m 4 kg
         -> 1.9 m and 52 kg of arm; cylinders of radius 0.05 m, CM at mid-length.
  ee   : frame at the tip of link7.
Root joint: free-flyer. Joint limits +-170 deg, 30 N m, 1.5 rad/s.
-->
<robot name="spatial7">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="400"/>
      <inertia ixx="96" ixy="0" ixz="0" iyy="96" iyz="0" izz="96"/>
    </inertial>
  </link>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="8"/>
      <inertia ixx="0.0116667" ixy="0" ixz="0" iyy="0.0116667" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0.3 0 0.6" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96706" upper="2.96706" effort="30" velocity="1.5"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="8"/>
      <inertia ixx="0.0116667" ixy="0" ixz="0" iyy="0.0116667" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.96706" upper="2.96706" effort="30" velocity="1.5"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0 0 0.35" rpy="0 0 0"/>
      <mass value="12"/>
      <inertia ixx="0.4975" ixy="0" ixz="0" iyy="0.4975" iyz="0" izz="0.015"/>
    </inertial>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96706" upper="2.96706" effort="30" velocity="1.5"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="6"/>
      <inertia ixx="0.00875" ixy="0" ixz="0" iyy="0.00875" iyz="0" izz="0.0075"/>
    </inertial>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="0 0 0.7" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.96706" upper="2.96706" effort="30" velocity="1.5"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="0 0 0.35" rpy="0 0 0"/>
      <mass value="10"/>
      <inertia ixx="0.414583" ixy="0" ixz="0" iyy="0.414583" iyz="0" izz="0.0125"/>
    </inertial>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/><child link="link5"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96706" upper="2.96706" effort="30" velocity="1.5"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.00333333" ixy="0" ixz="0" iyy="0.00333333" iyz="0" izz="0.005"/>
    </inertial>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/><child link="link6"/>
    <origin xyz="0 0 0.7" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.96706" upper="2.96706" effort="30" velocity="1.5"/>
  </joint>
  <link name="link7">
    <inertial>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.005"/>
    </inertial>
  </link>
  <joint name="joint7" type="revolute">
    <parent link="link6"/><child link="link7"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96706" upper="2.96706" effort="30" velocity="1.5"/>
  </joint>
  <link name="ee"/>
  <joint name="ee_joint" type="fixed">
    <parent link="link7"/><child link="ee"/>
    <origin xyz="0 0 0.15" rpy="0 0 0"/>
  </joint>
</robot>
