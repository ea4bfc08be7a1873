# Schunk WSG 50-110 with WSG-FMF fingers (docs/grippers.md). Fields: docs/grippers.md, "A spec file".
name: wsg50
type: wsg_50
description: Schunk (Weiss Robotics) WSG 50-110 servo-electric gripper with WSG-FMF fingers
model: wsg50.urdf
palm: base_link
fingers: [jaw_left_joint, jaw_right_joint]
frame:
  origin: [0, 0, 0]
  approach: [0, 0, 1]
  closing: [1, 0, 0]
grasp_force: 80.0      # N per jaw: the WSG 50's maximum grip force
close_speed: 0.1       # m/s of the opening, chosen (the WSG 50 closes at up to 0.42 m/s)
hand_mass: 1.2         # kg
finger_mass: 0.07      # kg per jaw with its finger (estimate: not published)
sources:
  grip force: "5-80 N, configurable (Weiss Robotics WSG 50 data sheet)"
  stroke: "110 mm, 55 mm per jaw (Weiss Robotics WSG 50-110 data sheet)"
  speed: "up to 420 mm/s (Weiss Robotics WSG 50 data sheet)"
  mass: "1.2 kg without fingers (Weiss Robotics WSG 50 data sheet)"
