"""Grasp transfer onto an augmented object: the pad centre follows D about the centre, R is kept."""

from __future__ import annotations

import numpy as np

from qdgset.grippers.panda import TCP_Z, grasp_pose
from qdgset.pipeline.bootstrap import transfer_poses, transfer_summary


def _random_poses(n, rng):
    from scipy.spatial.transform import Rotation

    P = np.tile(np.eye(4), (n, 1, 1))
    P[:, :3, :3] = Rotation.random(n, random_state=1).as_matrix()
    P[:, :3, 3] = rng.normal(scale=0.1, size=(n, 3))
    return P


def test_pad_centre_follows_the_deformation_orientation_kept():
    rng = np.random.default_rng(0)
    P = _random_poses(20, rng)
    d, c = np.array([0.5, 1.2, 1.5]), np.array([0.01, -0.02, 0.03])
    Q = transfer_poses(P, d, c, tcp_z=TCP_Z)
    np.testing.assert_array_equal(Q[:, :3, :3], P[:, :3, :3])
    tcp = P[:, :3, 3] + TCP_Z * P[:, :3, 2]
    tcp2 = Q[:, :3, 3] + TCP_Z * Q[:, :3, 2]
    np.testing.assert_allclose(tcp2, c + d * (tcp - c), atol=1e-15)
    np.testing.assert_array_equal(Q[:, 3], P[:, 3])
    assert not np.shares_memory(P, Q)


def test_identity_and_box_example():
    rng = np.random.default_rng(1)
    P = _random_poses(5, rng)
    np.testing.assert_allclose(transfer_poses(P, [1, 1, 1], [0.3, 0.2, 0.1], tcp_z=TCP_Z), P, atol=1e-15)
    # a side grasp on a box face at x = 0.02: stretching the box 1.5x along x moves the pad centre to x = 0.03
    T = grasp_pose(tcp=[0.02, 0.0, 0.0], approach=[-1.0, 0.0, 0.0], closing=[0.0, 1.0, 0.0])
    Q = transfer_poses(T[None], [1.5, 1.0, 1.0], [0.0, 0.0, 0.0], tcp_z=TCP_Z)[0]
    np.testing.assert_allclose(Q[:3, 3] + TCP_Z * Q[:3, 2], [0.03, 0.0, 0.0], atol=1e-12)
    assert transfer_poses(np.zeros((0, 4, 4)), [1, 2, 3], [0, 0, 0], tcp_z=TCP_Z).shape == (0, 4, 4)


def test_summary_threshold():
    s = transfer_summary(np.array([1, 0, 1, 1]), 4, 3)
    assert s == {"transferred": 4, "carried_over": 3, "rate": 0.75, "threshold": 3, "success": True}
    assert not transfer_summary(np.zeros(0), 0, 500)["success"]


def test_another_grippers_pad_centre_follows_the_deformation():
    """A gripper other than the Panda moves its own pad centre (the bug: the Panda's TCP height was used)."""
    from qdgset.grippers.load import load_gripper

    wsg = load_gripper("wsg50")
    assert abs(wsg.tcp_z - TCP_Z) > 1e-3
    T = grasp_pose(tcp=[0.02, 0.0, 0.0], approach=[-1.0, 0.0, 0.0], closing=[0.0, 1.0, 0.0], tcp_z=wsg.tcp_z)
    Q = transfer_poses(T[None], [1.5, 1.0, 1.0], [0.0, 0.0, 0.0], tcp_z=wsg.tcp_z)[0]
    np.testing.assert_allclose(Q[:3, 3] + wsg.tcp_z * Q[:3, 2], [0.03, 0.0, 0.0], atol=1e-12)
