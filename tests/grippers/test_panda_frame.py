"""The gripper frame (docs/conventions.md, ACRONYM's Franka frame) and the documented offsets."""

from __future__ import annotations

import mujoco
import numpy as np
import trimesh

from qdgset.grippers import panda
from qdgset.objects.prepare import prepare_object
from qdgset.sim.scene import build_scene
from qdgset.sim.protocol import get_protocol


def test_hull_offsets_match_documented_constants():
    g = panda.hand_geometry()
    left_tip = g.finger_left[:, 2].max() + panda.FINGER_JOINT_Z
    assert abs(left_tip - panda.FINGERTIP_Z) < 1e-3
    assert abs(g.hand[:, 2].max() - panda.PALM_Z) < 1e-3
    # The hand body is long along x in the gripper frame (fingers close along x).
    ext = g.hand.max(0) - g.hand.min(0)
    assert ext[0] > 0.19 and ext[1] < 0.07
    # Pads: the left finger's innermost face lies on x = 0 of its body frame (closed) ...
    pad = g.finger_left[np.abs(g.finger_left[:, 0]) < 5e-4]
    assert pad[:, 2].min() + panda.FINGER_JOINT_Z < panda.PAD_Z_MIN + 1e-3
    assert pad[:, 2].max() + panda.FINGER_JOINT_Z > panda.PAD_Z_MAX - 1e-3
    # ... and the right finger mirrors it.
    np.testing.assert_allclose(np.sort(g.finger_right[:, 0]), np.sort(-g.finger_left[:, 0]), atol=1e-9)


def test_open_fingers_span_eight_centimetres_along_x():
    obj = prepare_object(trimesh.creation.box(extents=[0.02, 0.02, 0.02]), mass=0.05)
    scene = build_scene(obj, get_protocol("qdg-shake"))
    m = scene.model
    d = mujoco.MjData(m)
    for name in ("finger_left", "finger_right"):
        d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)]] = panda.MAX_FINGER
    d.qpos[scene.object_qpos][:3] = [1.0, 1.0, 1.0]
    mujoco.mj_kinematics(m, d)
    left = d.geom_xpos[scene.left_geoms[0]]
    right = d.geom_xpos[scene.right_geoms[0]]
    assert left[0] > 0.04 and right[0] < -0.04  # fingers on ±x
    assert abs(left[1]) < 1e-4 and abs(right[1]) < 1e-4  # mesh centroids, centred to 0.1 mm


def test_grasp_pose_puts_pad_centre_on_target():
    T = panda.grasp_pose([0.1, 0.2, 0.3], [0, 1, 0], [0, 0, 1])
    np.testing.assert_allclose(T[:3, :3] @ [0, 0, panda.TCP_Z] + T[:3, 3], [0.1, 0.2, 0.3], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0, 1, 0])  # +z = approach
    np.testing.assert_allclose(T[:3, 0], [0, 0, 1])  # x = closing direction
    assert np.isclose(np.linalg.det(T[:3, :3]), 1.0)
