# UFactory xArm Gripper, a parallel four-bar linkage (docs/grippers.md). Fields: docs/grippers.md, "A spec file".
name: xarm
type: xarm_gripper
description: UFactory xArm Gripper (parallel linkage, fingertips on an arc)
model: xarm_gripper.urdf
palm: xarm_gripper_base_link
fingers: [drive_joint, right_outer_knuckle_joint]   # the cranks (outer knuckles)
pads: [left_finger_joint, right_finger_joint]       # the pad links, counter-rotating to stay parallel
frame:
  origin: [0, 0, 0]
  approach: [0, 0, 1]
  closing: [0, 1, 0]     # the URDF's jaws close along its y axis
grasp_force: 30.0        # N per finger: assumed, see sources
close_speed: 0.1         # m/s of the opening, chosen
sources:
  geometry: "pybullet_data xarm/xarm6_with_gripper.urdf (UFactory xArm description), gripper links only"
  grip force: "assumed 30 N; UFactory's data sheet could not be consulted offline: check it before relying on force-sensitive labels"
  masses: "the URDF's inertials"
