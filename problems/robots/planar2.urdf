<?xml version="1.0"?>
<!--
planar2 - spacecraft with a 2-link planar arm (Dubowsky & Papadopoulos 1993, Fig. 11).
Used for dynamic singularities and the PIW / PDW (Figs. 11-14).
The paper gives no numbers for this system; these are chosen so that the
spacecraft is only a few times heavier than the arm, which makes the dynamic
singularities clearly different from the fixed-base ones (q2 = 0, pi):
  base  : 1.0 m x 1.0 m plate, m0 = 20 kg, Izz = m0 (a^2+b^2)/12 = 3.333 kg m^2,
          CM at the base frame origin; the arm is mounted at (0.5, 0) m.
  link1 : l1 = 1.0 m, m1 = 4 kg, CM at l1/2, slender rod Izz = m l^2/12 (+ r = 0.03 m).
  link2 : l2 = 1.0 m, m2 = 4 kg, CM at l2/2, same.
  ee    : frame at the tip of link2.
Root joint: planar (x, y, theta). Joint limits +-170 deg, 20 N m, 2 rad/s.
-->
<robot name="planar2">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="20"/>
      <inertia ixx="1.68333" ixy="0" ixz="0" iyy="1.68333" iyz="0" izz="3.33333"/>
    </inertial>
  </link>
  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.0018" ixy="0" ixz="0" iyy="0.334233" iyz="0" izz="0.334233"/>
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
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.0018" ixy="0" ixz="0" iyy="0.334233" iyz="0" izz="0.334233"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96706" upper="2.96706" effort="20" velocity="2"/>
  </joint>
  <link name="ee"/>
  <joint name="ee_joint" type="fixed">
    <parent link="link2"/><child link="ee"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
  </joint>
</robot>
