<?xml version="1.0"?>
<!--
  KUKA LWR 4: kinematic model written for nullspace-kinematics from the standard
  Denavit-Hartenberg table below (theta_i = q_i, a_i = 0), with KUKA's joint sign
  conventions and the flange as the tip frame. No meshes or inertias: kinematics only.

    joint   alpha_i   d_i (m)   position limit (deg)   velocity limit (deg/s)
    A1       +pi/2    0.3105    +-170                  110
    A2       -pi/2    0         +-120                  110
    A3       -pi/2    0.40      +-170                  128
    A4       +pi/2    0         +-120                  128
    A5       +pi/2    0.39      +-170                  204
    A6       -pi/2    0         +-120                  184
    A7           0    0.078     +-170                  184

  DH frame i = Rz(q_i) Tz(d_i) Rx(alpha_i) applied to frame i-1, so joint i+1 sits at the
  origin Tz(d_i) Rx(alpha_i) in the frame of link i and turns about its own z axis.
  Limits are in radians and rad/s. Effort (N m) is the data-sheet maximum joint torque;
  nullspace-kinematics does not use it.
-->
<robot name="kuka_lwr4">
  <link name="lwr4_link_0"/>
  <link name="lwr4_link_1"/>
  <link name="lwr4_link_2"/>
  <link name="lwr4_link_3"/>
  <link name="lwr4_link_4"/>
  <link name="lwr4_link_5"/>
  <link name="lwr4_link_6"/>
  <link name="lwr4_link_7"/>
  <link name="lwr4_flange"/>
  <joint name="lwr4_joint_1" type="revolute">
    <parent link="lwr4_link_0"/>
    <child link="lwr4_link_1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.9198621771937625" effort="176"/>
  </joint>
  <joint name="lwr4_joint_2" type="revolute">
    <parent link="lwr4_link_1"/>
    <child link="lwr4_link_2"/>
    <origin xyz="0 0 0.3105" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="1.9198621771937625" effort="176"/>
  </joint>
  <joint name="lwr4_joint_3" type="revolute">
    <parent link="lwr4_link_2"/>
    <child link="lwr4_link_3"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="2.234021442552742" effort="100"/>
  </joint>
  <joint name="lwr4_joint_4" type="revolute">
    <parent link="lwr4_link_3"/>
    <child link="lwr4_link_4"/>
    <origin xyz="0 0 0.40" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="2.234021442552742" effort="100"/>
  </joint>
  <joint name="lwr4_joint_5" type="revolute">
    <parent link="lwr4_link_4"/>
    <child link="lwr4_link_5"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="3.5604716740684323" effort="100"/>
  </joint>
  <joint name="lwr4_joint_6" type="revolute">
    <parent link="lwr4_link_5"/>
    <child link="lwr4_link_6"/>
    <origin xyz="0 0 0.39" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="3.2114058236695664" effort="38"/>
  </joint>
  <joint name="lwr4_joint_7" type="revolute">
    <parent link="lwr4_link_6"/>
    <child link="lwr4_link_7"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="3.2114058236695664" effort="38"/>
  </joint>
  <joint name="lwr4_flange_joint" type="fixed">
    <parent link="lwr4_link_7"/>
    <child link="lwr4_flange"/>
    <origin xyz="0 0 0.078" rpy="0 0 0"/>
  </joint>
</robot>
