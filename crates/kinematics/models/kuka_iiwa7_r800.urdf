<?xml version="1.0"?>
<!--
  KUKA LBR iiwa 7 R800: kinematic model written for nullspace-kinematics from the standard
  Denavit-Hartenberg table below (theta_i = q_i, a_i = 0), with KUKA's joint sign
  conventions and the flange as the tip frame. No meshes or inertias: kinematics only.

    joint   alpha_i   d_i (m)   position limit (deg)   velocity limit (deg/s)
    A1       -pi/2    0.34      +-170                  98
    A2       +pi/2    0         +-120                  98
    A3       +pi/2    0.40      +-170                  100
    A4       -pi/2    0         +-120                  130
    A5       -pi/2    0.40      +-170                  140
    A6       +pi/2    0         +-120                  180
    A7           0    0.126     +-175                  180

  DH frame i = Rz(q_i) Tz(d_i) Rx(alpha_i) applied to frame i-1, so joint i+1 sits at the
  origin Tz(d_i) Rx(alpha_i) in the frame of link i and turns about its own z axis.
  Limits are in radians and rad/s. Effort (N m) is the data-sheet maximum joint torque;
  nullspace-kinematics does not use it.
-->
<robot name="kuka_iiwa7_r800">
  <link name="iiwa7_link_0"/>
  <link name="iiwa7_link_1"/>
  <link name="iiwa7_link_2"/>
  <link name="iiwa7_link_3"/>
  <link name="iiwa7_link_4"/>
  <link name="iiwa7_link_5"/>
  <link name="iiwa7_link_6"/>
  <link name="iiwa7_link_7"/>
  <link name="iiwa7_flange"/>
  <joint name="iiwa7_joint_1" type="revolute">
    <parent link="iiwa7_link_0"/>
    <child link="iiwa7_link_1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.710422666954443" effort="176"/>
  </joint>
  <joint name="iiwa7_joint_2" type="revolute">
    <parent link="iiwa7_link_1"/>
    <child link="iiwa7_link_2"/>
    <origin xyz="0 0 0.34" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="1.710422666954443" effort="176"/>
  </joint>
  <joint name="iiwa7_joint_3" type="revolute">
    <parent link="iiwa7_link_2"/>
    <child link="iiwa7_link_3"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.7453292519943295" effort="110"/>
  </joint>
  <joint name="iiwa7_joint_4" type="revolute">
    <parent link="iiwa7_link_3"/>
    <child link="iiwa7_link_4"/>
    <origin xyz="0 0 0.40" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="2.2689280275926285" effort="110"/>
  </joint>
  <joint name="iiwa7_joint_5" type="revolute">
    <parent link="iiwa7_link_4"/>
    <child link="iiwa7_link_5"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="2.443460952792061" effort="110"/>
  </joint>
  <joint name="iiwa7_joint_6" type="revolute">
    <parent link="iiwa7_link_5"/>
    <child link="iiwa7_link_6"/>
    <origin xyz="0 0 0.40" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="3.141592653589793" effort="40"/>
  </joint>
  <joint name="iiwa7_joint_7" type="revolute">
    <parent link="iiwa7_link_6"/>
    <child link="iiwa7_link_7"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0543261909900767" upper="3.0543261909900767" velocity="3.141592653589793" effort="40"/>
  </joint>
  <joint name="iiwa7_flange_joint" type="fixed">
    <parent link="iiwa7_link_7"/>
    <child link="iiwa7_flange"/>
    <origin xyz="0 0 0.126" rpy="0 0 0"/>
  </joint>
</robot>
