# Robotiq 2F-140, read from Robotiq's ROS 2 description package as it ships (docs/grippers.md,
# "Robotiq 2F-85 and 2F-140"). Check it with: qdgset gripper check examples/grippers/robotiq_2f_140.yaml
name: robotiq_2f_140
type: robotiq_2f_140
description: Robotiq 2F-140 adaptive gripper (underactuated linkage, read as a parallel linkage)
# Where your copy of the package is, relative to this file (here: ../shared beside the checkout).
packages:
  robotiq_description: ../../../shared/grippers/robotiq_description
model: package://robotiq_description/urdf/robotiq_2f_140_gripper.urdf.xacro
palm: robotiq_140_base_link                # the base; the mounting face is its origin
fingers: [finger_joint, right_outer_knuckle_joint]                 # the cranks (outer knuckles)
pads: [left_inner_finger_joint, right_inner_finger_joint]          # the inner fingers, carrying the pads
# The package limits finger_joint to [0, 0.7] rad, where the pads open to only 128.7 mm; the data
# sheet's 140 mm stroke needs the crank to open 0.078 rad further (the pads still meet at 0.7).
limits: {finger_joint: [-0.078, 0.7]}
frame:
  origin: [0, 0, 0]
  approach: [0, 0, 1]
  closing: [0, 1, 0]   # the package's 2F-140 base has its fingers along y
grasp_force: 125.0     # N per finger: the data sheet's maximum grip force (10-125 N, set on the gripper)
close_speed: 0.1       # m/s of the opening: chosen, within the data sheet's 30-250 mm/s
hand_mass: 0.910       # kg: the data sheet's 1.025 kg less the moving links the model carries (2 x 0.057 kg)
sources:
  geometry: "robotiq_description (PickNik Robotics ros2_robotiq_gripper), collision meshes, unchanged"
  stroke: "140 mm (Robotiq 2F-140 product sheet)"
  grip force: "10-125 N (Robotiq 2F-140 product sheet)"
  speed: "30-250 mm/s (Robotiq 2F-140 product sheet)"
  mass: "1.025 kg (Robotiq 2F-140 product sheet); finger and knuckle masses: the URDF's inertials (the pad box has none: MuJoCo's 1000 kg/m3)"
notes:
  - "underactuated: the real fingertips stay parallel only until the proximal phalanx touches; its adaptive (encompassing) mode, where the inner finger turns inwards about its joint, is not modelled"
  - "the inner knuckles (the passive half of each four-bar) are not collision geometry"
