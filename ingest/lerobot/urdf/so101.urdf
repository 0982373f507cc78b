<?xml version="1.0"?>
<!-- SO-101 arm kinematics, written by activescale from the joint table of TheRobotStudio/SO-ARM100
     @ 385e8d7c68e24945df6c60d9bd68837a4b7411ae : Simulation/SO101/so101_new_calib.urdf (Apache-2.0;
     generated there by onshape-to-robot): each joint's origin (xyz, rpy), axis and limits, and the fixed
     gripper_frame_joint to the tool frame gripper_frame_link, transcribed unchanged. Kinematics only: no
     meshes, inertia or transmissions. "new calib" is LeRobot's calibration (LeRobot >= 0.2, SO101Follower
     with use_degrees): every joint is 0 at the middle of its calibrated range, which is what
     `shoulder_pan.pos` ... `wrist_roll.pos` report (degrees). -->
<robot name="so101">
  <link name="base_link"/>
  <link name="shoulder_link"/>
  <link name="upper_arm_link"/>
  <link name="lower_arm_link"/>
  <link name="wrist_link"/>
  <link name="gripper_link"/>
  <link name="gripper_frame_link"/>
  <link name="moving_jaw_so101_v1_link"/>
  <joint name="shoulder_pan" type="revolute"><parent link="base_link"/><child link="shoulder_link"/><origin xyz="0.0388353 -8.97657e-09 0.0624" rpy="3.14159 4.18253e-17 -3.14159"/><axis xyz="0 0 1"/><limit lower="-1.91986" upper="1.91986" effort="10" velocity="10"/></joint>
  <joint name="shoulder_lift" type="revolute"><parent link="shoulder_link"/><child link="upper_arm_link"/><origin xyz="-0.0303992 -0.0182778 -0.0542" rpy="-1.5708 -1.5708 0"/><axis xyz="0 0 1"/><limit lower="-1.74533" upper="1.74533" effort="10" velocity="10"/></joint>
  <joint name="elbow_flex" type="revolute"><parent link="upper_arm_link"/><child link="lower_arm_link"/><origin xyz="-0.11257 -0.028 1.73763e-16" rpy="-3.63608e-16 8.74301e-16 1.5708"/><axis xyz="0 0 1"/><limit lower="-1.69" upper="1.69" effort="10" velocity="10"/></joint>
  <joint name="wrist_flex" type="revolute"><parent link="lower_arm_link"/><child link="wrist_link"/><origin xyz="-0.1349 0.0052 3.62355e-17" rpy="4.02456e-15 8.67362e-16 -1.5708"/><axis xyz="0 0 1"/><limit lower="-1.65806" upper="1.65806" effort="10" velocity="10"/></joint>
  <joint name="wrist_roll" type="revolute"><parent link="wrist_link"/><child link="gripper_link"/><origin xyz="5.55112e-17 -0.0611 0.0181" rpy="1.5708 0.0486795 3.14159"/><axis xyz="0 0 1"/><limit lower="-2.74385" upper="2.84121" effort="10" velocity="10"/></joint>
  <joint name="gripper_frame_joint" type="fixed"><parent link="gripper_link"/><child link="gripper_frame_link"/><origin xyz="-0.0079 -0.000218121 -0.0981274" rpy="0 3.14159 0"/></joint>
  <joint name="gripper" type="revolute"><parent link="gripper_link"/><child link="moving_jaw_so101_v1_link"/><origin xyz="0.0202 0.0188 -0.0234" rpy="1.5708 -5.24284e-08 -1.41553e-15"/><axis xyz="0 0 1"/><limit lower="-0.174533" upper="1.74533" effort="10" velocity="10"/></joint>
</robot>
