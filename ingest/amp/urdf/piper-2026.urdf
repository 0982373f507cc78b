<?xml version="1.0"?>
<!-- Piper arm kinematics (piper-2026), written by activescale from the joint table of
     agilexrobotics/agx_arm_urdf piper/urdf/piper_description.urdf (2026-03, MIT); firmware >= S-V1.6-3.
     Kinematic chain only: base_link -> link6 (flange). Tool and camera offsets live in the rig file. -->
<robot name="piper-2026">
  <link name="base_link"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link1"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link2"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link3"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link4"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link5"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link6"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <joint name="joint1" type="revolute"><parent link="base_link"/><child link="link1"/><origin xyz="0 0 0.123" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2.6179938" upper="2.6179938" effort="100" velocity="5"/></joint>
  <joint name="joint2" type="revolute"><parent link="link1"/><child link="link2"/><origin xyz="0 0 0" rpy="1.5707963 -0.1357866 -3.1415926"/><axis xyz="0 0 1"/><limit lower="0" upper="3.1415926" effort="100" velocity="5"/></joint>
  <joint name="joint3" type="revolute"><parent link="link2"/><child link="link3"/><origin xyz="0.28503 0 0" rpy="0 0 -1.7938494"/><axis xyz="0 0 1"/><limit lower="-2.9670597" upper="0" effort="100" velocity="5"/></joint>
  <joint name="joint4" type="revolute"><parent link="link3"/><child link="link4"/><origin xyz="-0.02198 -0.25075 0" rpy="1.5707963 0 0"/><axis xyz="0 0 1"/><limit lower="-1.7453292" upper="1.7453292" effort="100" velocity="5"/></joint>
  <joint name="joint5" type="revolute"><parent link="link4"/><child link="link5"/><origin xyz="0 0 0" rpy="-1.5707963 0 0"/><axis xyz="0 0 1"/><limit lower="-1.2217304" upper="1.2217304" effort="100" velocity="5"/></joint>
  <joint name="joint6" type="revolute"><parent link="link5"/><child link="link6"/><origin xyz="8.8259E-05 -0.091 0" rpy="1.5707963 0 0"/><axis xyz="0 0 1"/><limit lower="-2.0943951" upper="2.0943951" effort="100" velocity="5"/></joint>
</robot>
