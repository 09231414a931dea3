<?xml version="1.0"?>
<!-- KUKA KR 240 R2900 ultra, written by millpose (sim::robot::kr240::urdf) from the facts file:
     modified DH kinematics, KUKA's R2900-2 masses and inertias, primitive shapes. Joint angles are
     KUKA's A1..A6 in radians; all zero is the arm stretched horizontally. Do not edit: regenerate. -->
<robot name="kr240_r2900_ultra">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.25" rpy="0 0 0"/>
      <mass value="225.96"/>
      <inertia ixx="12.83" ixy="0" ixz="0" iyy="9.01" iyz="0" izz="14.3"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.45" length="0.45"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.45" length="0.45"/></geometry>
    </collision>
  </link>
  <link name="link_1">
    <inertial>
      <origin xyz="0.15 0 -0.25" rpy="0 0 0"/>
      <mass value="367.37"/>
      <inertia ixx="31.79" ixy="0" ixz="0" iyy="13.33" iyz="0" izz="34.18"/>
    </inertial>
    <visual>
      <origin xyz="0.15 0 -0.2" rpy="0 0 0"/>
      <geometry><box size="0.9 0.7 0.45"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.15 0 -0.2" rpy="0 0 0"/>
      <geometry><box size="0.9 0.7 0.45"/></geometry>
    </collision>
  </link>
  <link name="link_2">
    <inertial>
      <origin xyz="0.675 0 0" rpy="0 0 0"/>
      <mass value="250.56"/>
      <inertia ixx="6.11" ixy="0" ixz="0" iyy="82.75" iyz="0" izz="83.26"/>
    </inertial>
    <visual>
      <origin xyz="0.675 0 0" rpy="0 0 0"/>
      <geometry><box size="1.55 0.32 0.36"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.675 0 0" rpy="0 0 0"/>
      <geometry><box size="1.55 0.32 0.36"/></geometry>
    </collision>
  </link>
  <link name="link_3">
    <inertial>
      <origin xyz="-0.02 0.3 0" rpy="0 0 0"/>
      <mass value="191.53"/>
      <inertia ixx="3.51" ixy="0" ixz="0" iyy="21.24" iyz="0" izz="22.26"/>
    </inertial>
    <visual>
      <origin xyz="-0.02 0.1 0" rpy="0 0 0"/>
      <geometry><box size="0.45 0.5 0.4"/></geometry>
    </visual>
    <collision>
      <origin xyz="-0.02 0.1 0" rpy="0 0 0"/>
      <geometry><box size="0.45 0.5 0.4"/></geometry>
    </collision>
  </link>
  <link name="link_4">
    <inertial>
      <origin xyz="0 0 -0.45" rpy="0 0 0"/>
      <mass value="47.94"/>
      <inertia ixx="0.201" ixy="0" ixz="0" iyy="1.616" iyz="0" izz="1.64"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <geometry><cylinder radius="0.13" length="1"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <geometry><cylinder radius="0.13" length="1"/></geometry>
    </collision>
  </link>
  <link name="link_5">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="23.69"/>
      <inertia ixx="0.343" ixy="0" ixz="0" iyy="0.197" iyz="0" izz="0.348"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.22 0.22 0.26"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.22 0.22 0.26"/></geometry>
    </collision>
  </link>
  <link name="link_6">
    <inertial>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <mass value="12.25"/>
      <inertia ixx="0.0369" ixy="0" ixz="0" iyy="0.037" iyz="0" izz="0.0483"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.08" length="0.05"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.08" length="0.05"/></geometry>
    </collision>
  </link>
  <link name="flange"/>
  <joint name="a1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0.675" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-3.2288591161895095" upper="3.2288591161895095" effort="7290" velocity="1.8325957145940461"/>
  </joint>
  <joint name="a2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0.35 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.443460952792061" upper="-0.08726646259971647" effort="9240" velocity="1.7627825445142729"/>
  </joint>
  <joint name="a3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="1.35 0 0" rpy="0 0 -1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.705260340591211" effort="7295" velocity="1.8675022996339325"/>
  </joint>
  <joint name="a4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="-0.041 1.2 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.1086523819801535" upper="6.1086523819801535" effort="2324" velocity="2.3736477827122884"/>
  </joint>
  <joint name="a5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.138028333693054" upper="2.138028333693054" effort="2326" velocity="2.251474735072685"/>
  </joint>
  <joint name="a6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0 0.24 0" rpy="1.5707963267948966 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.1086523819801535" upper="6.1086523819801535" effort="1493" velocity="3.595378259108319"/>
  </joint>
  <joint name="flange_fixed" type="fixed">
    <parent link="link_6"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
