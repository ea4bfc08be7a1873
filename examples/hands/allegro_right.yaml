# Wonik Robotics Allegro Hand v3, right, from MuJoCo Menagerie's MJCF as it ships (docs/grippers.md,
# "Hands"). Check it with: qdgset gripper check examples/hands/allegro_right.yaml
name: allegro_right
type: allegro_right
description: Allegro Hand v3 (right), 4 fingers x 4 joints, position-controlled
# Where your copy of the model is, relative to this file (here: ../shared beside the checkout).
model: ../../../shared/hands/wonik_allegro/right_hand.xml
palm: palm
# Palm frame: the fingers point along +z, the palm face looks along +x (the thumb closes towards it).
frame:
  origin: [0.0111, 0, -0.02]   # on the palm face, between the finger bases and the thumb
  approach: [1, 0, 0]          # out of the palm face
  closing: [0, 0, 1]           # the hand's x axis: along the fingers (the rotation shake turns about it)
fingers: {thumb: th_base, index: ff_base, middle: mf_base, ring: rf_base}
thumb: thumb
# Every joint: [N·m, where the figure comes from].
effort:
  "*": [0.7, "0.70 N·m maximum joint torque, Allegro Hand data sheet (Wonik Robotics), as recalled: not checked against the sheet here"]
preshape: {thj0: 1.2}          # the thumb turned to face the fingers, every other joint straight (0)
synergies:
  pinch:          # thumb tip against index tip
    ffj1: [0, 0.9]
    ffj2: [0, 0.7]
    ffj3: [0, 0.5]
    thj0: [1.2, 1.396]
    thj2: [0, 1.1]
    thj3: [0, 0.3]
  pinch_middle:
    mfj1: [0, 0.9]
    mfj2: [0, 0.7]
    mfj3: [0, 0.5]
    thj0: [1.2, 1.396]
    thj1: [0, 1.0]
    thj2: [0, 0.7]
    thj3: [0, 0.7]
  tripod:
    ffj1: [0, 0.9]
    ffj2: [0, 0.7]
    ffj3: [0, 0.5]
    mfj1: [0, 0.9]
    mfj2: [0, 0.7]
    mfj3: [0, 0.5]
    thj0: [1.2, 1.396]
    thj1: [0, 0.8]
    thj2: [0, 0.7]
    thj3: [0, 0.7]
  power:          # every finger wraps
    "?fj1": [0, 1.5]
    "?fj2": [0, 1.5]
    "?fj3": [0, 1.2]
    thj0: [1.2, 1.396]
    thj1: [0, 0.8]
    thj2: [0, 1.2]
    thj3: [0, 1.2]
sources:
  geometry: "MuJoCo Menagerie wonik_allegro/right_hand.xml: collision boxes and capsules, unchanged"
  mass: "the visual STL meshes at the model's density 800 kg/m³ (0.6445 kg as MuJoCo compiles it); kept when the visuals are dropped"
  effort: "Allegro Hand data sheet, 0.70 N·m per joint (as recalled, see effort)"
notes:
  - "the grasp frame (origin, approach) is ours: the model does not state one"
