<?xml version="1.0"?>
<!-- Piper arm kinematics (piper-2025), written by activescale from the joint table of
     agilexrobotics/Piper_ros_moveit src/piper_description/urdf/piper_description.urdf (2025-02, MIT); firmware < S-V1.6-3. joint1 upper limit published as 2.168, taken as 2.618 (symmetric, matches the SDK limit)..
     Kinematic chain only: base_link -> link6 (flange). Tool and camera offsets live in the rig file. -->
<robot name="piper-2025">
  <link name="base_link"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link1"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link2"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link3"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link4"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link5"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link6"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <joint name="joint1" type="revolute"><parent link="base_link"/><child link="link1"/><origin xyz="0 0 0.123" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2.618" upper="2.618" effort="100" velocity="5"/></joint>
  <joint name="joint2" type="revolute"><parent link="link1"/><child link="link2"/><origin xyz="0 0 0" rpy="1.5708 -0.10095 -3.1416"/><axis xyz="0 0 1"/><limit lower="0" upper="3.1416" effort="100" velocity="5"/></joint>
  <joint name="joint3" type="revolute"><parent link="link2"/><child link="link3"/><origin xyz="0.28503 0 0" rpy="0 0 -1.759"/><axis xyz="0 0 1"/><limit lower="-2.967" upper="0" effort="100" velocity="5"/></joint>
  <joint name="joint4" type="revolute"><parent link="link3"/><child link="link4"/><origin xyz="-0.021984 -0.25075 0" rpy="1.5708 0 0"/><axis xyz="0 0 1"/><limit lower="-1.745" upper="1.745" effort="100" velocity="5"/></joint>
  <joint name="joint5" type="revolute"><parent link="link4"/><child link="link5"/><origin xyz="0 0 0" rpy="-1.5708 0 0"/><axis xyz="0 0 1"/><limit lower="-1.22" upper="1.22" effort="100" velocity="5"/></joint>
  <joint name="joint6" type="revolute"><parent link="link5"/><child link="link6"/><origin xyz="8.8259E-05 -0.091 0" rpy="1.5708 0 0"/><axis xyz="0 0 1"/><limit lower="-2.0944" upper="2.0944" effort="100" velocity="5"/></joint>
</robot>
