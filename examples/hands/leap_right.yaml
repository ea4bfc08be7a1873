# LEAP Hand (CMU), right, from MuJoCo Menagerie's MJCF as it ships, visual meshes missing
# (docs/grippers.md, "Hands"). Check it with: qdgset gripper check examples/hands/leap_right.yaml
name: leap_right
type: leap_right
description: LEAP Hand (right), 4 fingers x 4 joints, Dynamixel servos
model: ../../../shared/hands/leap_hand/right_hand.xml
palm: palm
# Palm frame: the fingers point along +x, the palm face looks along -z.
frame:
  origin: [-0.03, -0.04, -0.035]
  approach: [0, 0, -1]
  closing: [1, 0, 0]           # along the fingers
fingers: {thumb: th_mp, index: if_bs, middle: mf_bs, ring: rf_bs}
thumb: thumb
effort:
  "*": [0.5, "assumed: below the Dynamixel XC330-M288-T's stall torque (about 0.9 N·m at 12 V, ROBOTIS e-manual, as recalled); LEAP's own software limits the current"]
preshape: {th_cmc: 1.0}        # the thumb turned in front of the palm
synergies:
  pinch:
    if_mcp: [0, 0.9]
    if_pip: [0, 0.6]
    if_dip: [0, 0.4]
    th_cmc: [1.0, 1.75]
    th_mcp: [0, 0.8]
  pinch_middle:
    mf_mcp: [0, 0.9]
    mf_pip: [0, 0.6]
    mf_dip: [0, 0.4]
    th_cmc: [1.0, 1.2]
    th_mcp: [0, 1.4]
    th_ipl: [0, 0.5]
  tripod:
    if_mcp: [0, 0.9]
    if_pip: [0, 0.6]
    if_dip: [0, 0.4]
    mf_mcp: [0, 0.9]
    mf_pip: [0, 0.6]
    mf_dip: [0, 0.4]
    th_cmc: [1.0, 1.2]
    th_mcp: [0, 1.3]
    th_ipl: [0, 0.5]
  power:
    "?f_mcp": [0, 1.6]
    "?f_pip": [0, 1.5]
    "?f_dip": [0, 1.2]
    th_cmc: [1.0, 1.3]
    th_mcp: [0, 1.4]
    th_ipl: [0, 1.0]
sources:
  geometry: "MuJoCo Menagerie leap_hand/right_hand.xml: collision boxes and the two fingertip meshes, unchanged"
  mass: "the model's explicit inertials (0.746 kg)"
notes:
  - "the visual meshes are not in the shared copy: they are skipped (they never collide and carry no mass here)"
  - "the grasp frame (origin, approach) is ours: the model does not state one"
