<?xml version="1.0"?>
<!--
planar3 - spacecraft with a 3-link redundant planar arm (Dubowsky & Papadopoulos
1993, Figs. 7-8: the EDM fuel experiment, I -> F in 2 s).
The paper does not publish the parameters of this system; these are ours:
  base  : 1.0 m x 1.0 m plate, m0 = 30 kg, Izz = m0 (a^2+b^2)/12 = 5.0 kg m^2,
          CM at the base frame origin; the arm is mounted at (0.5, 0) m.
  link1 : l = 0.8 m, m = 3 kg, CM at l/2, slender rod (r = 0.03 m).
  link2 : l = 0.8 m, m = 3 kg, CM at l/2.
  link3 : l = 0.5 m, m = 2 kg, CM at l/2.
  ee    : frame at the tip of link3.
Root joint: planar (x, y, theta). Joint limits +-170 deg, 20 N m, 2 rad/s.
-->
<robot name="planar3">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="30"/>
      <inertia ixx="2.525" ixy="0" ixz="0" iyy="2.525" iyz="0" izz="5"/>
    </inertial>
  </link>
  <link name="link1">
    <inertial>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <mass value="3"/>
      <inertia ixx="0.00135" ixy="0" ixz="0" iyy="0.160675" iyz="0" izz="0.160675"/>
    </inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96706" upper="2.96706" effort="20" velocity="2"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <mass value="3"/>
      <inertia ixx="0.00135" ixy="0" ixz="0" iyy="0.160675" iyz="0" izz="0.160675"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0.8 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96706" upper="2.96706" effort="20" velocity="2"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="2"/>
      <inertia ixx="0.0009" ixy="0" ixz="0" iyy="0.0421167" iyz="0" izz="0.0421167"/>
    </inertial>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0.8 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96706" upper="2.96706" effort="20" velocity="2"/>
  </joint>
  <link name="ee"/>
  <joint name="ee_joint" type="fixed">
    <parent link="link3"/><child link="ee"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
  </joint>
</robot>
