<?xml version="1.0"?>
<!-- UFactory xArm Gripper, free-floating: the gripper links and joints of pybullet_data's
     xarm/xarm6_with_gripper.urdf (xArm description, BSD-3-Clause), collision meshes only.
     Frame: xarm_gripper_base_link (origin at the flange, +z approach, jaws closing along y).
     A parallel four-bar linkage: drive_joint turns the outer knuckle, the finger counter-rotates
     (mimic) and stays parallel; drive 0 = open, 0.85 rad = shut. -->
<robot name="xarm_gripper">
  <link name="xarm_gripper_base_link">
    <inertial>
      <origin rpy="0 0 0" xyz="-0.00065489 -0.0018497 0.048028"/>
      <mass value="0.54156"/>
      <inertia ixx="0.00047106" ixy="3.9292E-07" ixz="2.6537E-06" iyy="0.00033072" iyz="-1.0975E-05" izz="0.00025642"/>
    </inertial>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="package://pybullet_data/xarm/xarm_gripper/meshes/base_link.STL"/>
      </geometry>
    </collision>
  </link>
  <link name="left_outer_knuckle">
    <inertial>
      <origin rpy="0 0 0" xyz="2.9948E-14 0.021559 0.015181"/>
      <mass value="0.033618"/>
      <inertia ixx="1.9111E-05" ixy="-1.8803E-17" ixz="-1.1002E-17" iyy="6.6256E-06" iyz="-7.3008E-06" izz="1.3185E-05"/>
    </inertial>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="package://pybullet_data/xarm/xarm_gripper/meshes/left_outer_knuckle.STL"/>
      </geometry>
    </collision>
  </link>
  <joint name="drive_joint" type="revolute">
    <origin rpy="0 0 0" xyz="0 0.035 0.059098"/>
    <parent link="xarm_gripper_base_link"/>
    <child link="left_outer_knuckle"/>
    <axis xyz="1 0 0"/>
    <limit effort="50" lower="0" upper="0.85" velocity="2"/>
  </joint>
  <link name="left_finger">
    <inertial>
      <origin rpy="0 0 0" xyz="-2.4536E-14 -0.016413 0.029258"/>
      <mass value="0.048304"/>
      <inertia ixx="1.7493E-05" ixy="-4.2156E-19" ixz="6.9164E-18" iyy="1.7225E-05" iyz="4.6433E-06" izz="5.1466E-06"/>
    </inertial>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="package://pybullet_data/xarm/xarm_gripper/meshes/left_finger.STL"/>
      </geometry>
    </collision>
  </link>
  <joint name="left_finger_joint" type="revolute">
    <origin rpy="0 0 0" xyz="0 0.035465 0.042039"/>
    <parent link="left_outer_knuckle"/>
    <child link="left_finger"/>
    <axis xyz="-1 0 0"/>
    <limit effort="50" lower="0" upper="0.85" velocity="2"/>
    <mimic joint="drive_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="left_inner_knuckle">
    <inertial>
      <origin rpy="0 0 0" xyz="1.86600784687907E-06 0.0220467847633621 0.0261334672830885"/>
      <mass value="0.0230125781256706"/>
      <inertia ixx="6.09490024271906E-06" ixy="6.06651326160071E-11" ixz="7.19102670500635E-11" iyy="6.01955084375188E-06" iyz="-2.75316812991721E-06" izz="5.07862004479903E-06"/>
    </inertial>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="package://pybullet_data/xarm/xarm_gripper/meshes/left_inner_knuckle.STL"/>
      </geometry>
    </collision>
  </link>
  <joint name="left_inner_knuckle_joint" type="revolute">
    <origin rpy="0 0 0" xyz="0 0.02 0.074098"/>
    <parent link="xarm_gripper_base_link"/>
    <child link="left_inner_knuckle"/>
    <axis xyz="1 0 0"/>
    <limit effort="50" lower="0" upper="0.85" velocity="2"/>
    <mimic joint="drive_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="right_outer_knuckle">
    <inertial>
      <origin rpy="0 0 0" xyz="-3.1669E-14 -0.021559 0.015181"/>
      <mass value="0.033618"/>
      <inertia ixx="1.9111E-05" ixy="-1.8789E-17" ixz="1.0986E-17" iyy="6.6256E-06" iyz="7.3008E-06" izz="1.3185E-05"/>
    </inertial>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="package://pybullet_data/xarm/xarm_gripper/meshes/right_outer_knuckle.STL"/>
      </geometry>
    </collision>
  </link>
  <joint name="right_outer_knuckle_joint" type="revolute">
    <origin rpy="0 0 0" xyz="0 -0.035 0.059098"/>
    <parent link="xarm_gripper_base_link"/>
    <child link="right_outer_knuckle"/>
    <axis xyz="-1 0 0"/>
    <limit effort="50" lower="0" upper="0.85" velocity="2"/>
    <mimic joint="drive_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="right_finger">
    <inertial>
      <origin rpy="0 0 0" xyz="2.5618E-14 0.016413 0.029258"/>
      <mass value="0.048304"/>
      <inertia ixx="1.7493E-05" ixy="-5.0014E-19" ixz="-7.5079E-18" iyy="1.7225E-05" iyz="-4.6435E-06" izz="5.1466E-06"/>
    </inertial>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="package://pybullet_data/xarm/xarm_gripper/meshes/right_finger.STL"/>
      </geometry>
    </collision>
  </link>
  <joint name="right_finger_joint" type="revolute">
    <origin rpy="0 0 0" xyz="0 -0.035465 0.042039"/>
    <parent link="right_outer_knuckle"/>
    <child link="right_finger"/>
    <axis xyz="1 0 0"/>
    <limit effort="50" lower="0" upper="0.85" velocity="2"/>
    <mimic joint="drive_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="right_inner_knuckle">
    <inertial>
      <origin rpy="0 0 0" xyz="1.866E-06 -0.022047 0.026133"/>
      <mass value="0.023013"/>
      <inertia ixx="6.0949E-06" ixy="-6.0665E-11" ixz="7.191E-11" iyy="6.0197E-06" iyz="2.7531E-06" izz="5.0784E-06"/>
    </inertial>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="package://pybullet_data/xarm/xarm_gripper/meshes/right_inner_knuckle.STL"/>
      </geometry>
    </collision>
  </link>
  <joint name="right_inner_knuckle_joint" type="revolute">
    <origin rpy="0 0 0" xyz="0 -0.02 0.074098"/>
    <parent link="xarm_gripper_base_link"/>
    <child link="right_inner_knuckle"/>
    <axis xyz="-1 0 0"/>
    <limit effort="50" lower="0" upper="0.85" velocity="2"/>
    <mimic joint="drive_joint" multiplier="1" offset="0"/>
  </joint>
</robot>
