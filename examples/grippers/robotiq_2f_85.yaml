# Robotiq 2F-85, read from Robotiq's ROS 2 description package as it ships (docs/grippers.md,
# "Robotiq 2F-85 and 2F-140"). Check it with: qdgset gripper check examples/grippers/robotiq_2f_85.yaml
name: robotiq_2f_85
type: robotiq_2f_85
description: Robotiq 2F-85 adaptive gripper (underactuated linkage, read as a parallel linkage)
# Where your copy of the package is, relative to this file (here: ../shared beside the checkout).
packages:
  robotiq_description: ../../../shared/grippers/robotiq_description
model: package://robotiq_description/urdf/robotiq_2f_85_gripper.urdf.xacro
args: {use_fake_hardware: true}            # the xacro's own arguments (none changes the geometry)
palm: robotiq_85_base_link                 # the base; the mounting face is its origin
fingers: [robotiq_85_left_knuckle_joint, robotiq_85_right_knuckle_joint]     # the cranks (outer knuckles)
pads: [robotiq_85_left_finger_tip_joint, robotiq_85_right_finger_tip_joint]  # the fingertips, kept parallel
frame:
  origin: [0, 0, 0]
  approach: [0, 0, 1]
  closing: [1, 0, 0]
grasp_force: 235.0     # N per finger: the data sheet's maximum grip force (20-235 N, set on the gripper)
close_speed: 0.1       # m/s of the opening: chosen, within the data sheet's 20-150 mm/s
hand_mass: 0.727       # kg: the data sheet's 0.925 kg less the moving links the model carries (2 x 0.099 kg)
sources:
  geometry: "robotiq_description (PickNik Robotics ros2_robotiq_gripper), collision meshes, unchanged"
  stroke: "85 mm (Robotiq 2F-85 product sheet)"
  grip force: "20-235 N (Robotiq 2F-85 product sheet)"
  speed: "20-150 mm/s (Robotiq 2F-85 product sheet)"
  mass: "0.925 kg (Robotiq 2F-85 product sheet); finger and knuckle masses: the URDF's inertials"
notes:
  - "underactuated: the real fingertips stay parallel only until the proximal phalanx touches; its adaptive (encompassing) mode, where the fingertip turns inwards about its joint, is not modelled"
  - "the inner knuckles (the passive half of each four-bar) are not collision geometry"
