# Barrett BH8-280, from the barrett_hand_description ROS package as it ships (xacro macro,
# COLLADA collision meshes; docs/grippers.md, "Hands"). Check it with:
# qdgset gripper check examples/hands/barrett_bh280.yaml
name: barrett_bh280
type: barrett_bh280
description: Barrett BH8-280, three fingers, one spread joint (fingers 1 and 2), one flexion drive per finger
packages:
  barrett_hand_description: ../../../shared/hands/barrett_hand_description
model: package://barrett_hand_description/robots/bh_alone.urdf.xacro
palm: bh_base_link
# MuJoCo cannot read COLLADA: each DAE is replaced by the package's STL twin (same vertices: their
# bounding boxes agree to 0.1 mm; knuckle.dae's twin is spelt knucke.stl).
meshes:
  meshes/palm_280.dae: meshes/stl/palm_280.stl
  meshes/knuckle.dae: meshes/stl/knucke.stl
  meshes/finger.dae: meshes/stl/finger.stl
  meshes/finger_tip.dae: meshes/stl/finger_tip.stl
frame:
  origin: [0, 0, 0.09]     # the palm's top face
  approach: [0, 0, 1]
  closing: [0, 1, 0]       # from finger 3 towards fingers 1 and 2
fingers: {f3: bh_finger_32_link, f1: bh_finger_11_link, f2: bh_finger_21_link}
joints: [bh_j11_joint, bh_j12_joint, bh_j22_joint, bh_j32_joint]   # the spread and the three flexion drives (the distal joints and bh_j21 are mimics)
effort:
  "bh_j1[23]_joint": [1.5, "assumed: about 15 N at the fingertip (the order of the BH8 data sheet's fingertip force, as recalled, not checked) on a 0.1 m lever"]
  "bh_j22_joint": [1.5, "assumed: as bh_j12_joint"]
  "bh_j32_joint": [1.5, "assumed: as bh_j12_joint"]
  "bh_j11_joint": [1.0, "assumed: the spread is held, not used to close"]
preshape: {bh_j11_joint: 0}   # fingers 1 and 2 side by side, opposite finger 3, all straight
# The spread: the search sets it per grasp within its range (a gene of its own) and holds it while closing.
spread: bh_j11_joint
synergies:
  all:
    bh_j12_joint: [0, 2.0]
    bh_j22_joint: [0, 2.0]
    bh_j32_joint: [0, 2.0]
# The URDF gives every link a mass (1 kg palm, 0.1 kg per link) with inertias of 1 and 0.01 kg·m²,
# far too large for links of this size: the masses are kept and the inertias come from the collision hulls.
masses:
  bh_base_link: 1.0
  bh_finger_11_link: 0.1
  bh_finger_12_link: 0.1
  bh_finger_13_link: 0.1
  bh_finger_21_link: 0.1
  bh_finger_22_link: 0.1
  bh_finger_23_link: 0.1
  bh_finger_32_link: 0.1
  bh_finger_33_link: 0.1
sources:
  geometry: "barrett_hand_description 0.1.2 (Robotnik), collision meshes (the STL twins of the DAE files)"
  mass: "the URDF's link masses (1.8 kg in all); inertias from the collision hulls"
notes:
  - "the tactile sensor links and Gazebo plugins of the xacro are dropped (no geometry)"
  - "the real hand's breakaway clutch (the distal link keeps closing after the proximal one stops) is not modelled: the distal joints follow the proximal ones rigidly (the URDF's mimic)"
