<?xml version="1.0"?>
<!-- Schunk (Weiss Robotics) WSG 50-110 with force-measuring fingers (WSG-FMF), free-floating.
     Geometry: the meshes pip's pybullet_data ships in gripper/meshes (base in metres, jaw guide and
     finger in millimetres), placed as in pybullet_data's wsg50_one_motor_gripper_new_free_base.sdf.
     Frame: the base link is the grasp frame (origin at the flange side of the base, +z the approach
     direction, the jaws closing along x). Joint 0 = jaws 110 mm apart; 0.055 = pads touching. -->
<robot name="wsg50">
  <link name="base_link">
    <inertial><origin xyz="0 0 0.036"/><mass value="1.2"/><inertia ixx="0.0009" iyy="0.0027" izz="0.0024" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><mesh filename="package://pybullet_data/gripper/meshes/WSG50_110.stl"/></geometry></collision>
  </link>
  <link name="jaw_left">
    <inertial><origin xyz="-0.006 0 0.05"/><mass value="0.07"/><inertia ixx="3e-5" iyy="3e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 -0.06"/><geometry><mesh filename="package://pybullet_data/gripper/meshes/GUIDE_WSG50_110.stl" scale="0.001 0.001 0.001"/></geometry></collision>
    <collision><origin xyz="0 0 -0.037"/><geometry><mesh filename="package://pybullet_data/gripper/meshes/WSG-FMF.stl" scale="0.001 0.001 0.001"/></geometry></collision>
  </link>
  <link name="jaw_right">
    <inertial><origin xyz="-0.006 0 0.05"/><mass value="0.07"/><inertia ixx="3e-5" iyy="3e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 -0.06"/><geometry><mesh filename="package://pybullet_data/gripper/meshes/GUIDE_WSG50_110.stl" scale="0.001 0.001 0.001"/></geometry></collision>
    <collision><origin xyz="0 0 -0.037"/><geometry><mesh filename="package://pybullet_data/gripper/meshes/WSG-FMF.stl" scale="0.001 0.001 0.001"/></geometry></collision>
  </link>
  <joint name="jaw_left_joint" type="prismatic">
    <parent link="base_link"/><child link="jaw_left"/>
    <origin xyz="-0.058 0 0.06" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.055" effort="80" velocity="0.21"/>
  </joint>
  <joint name="jaw_right_joint" type="prismatic">
    <parent link="base_link"/><child link="jaw_right"/>
    <origin xyz="0.058 0 0.06" rpy="0 0 3.14159265358979"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.055" effort="80" velocity="0.21"/>
    <mimic joint="jaw_left_joint" multiplier="1" offset="0"/>
  </joint>
</robot>
