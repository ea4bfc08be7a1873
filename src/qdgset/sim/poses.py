"""Pose arithmetic shared by the trial engines: checking pose arrays, the grasp key of the noise
streams, the object's free-joint state for a pose, slip at the pads, and the batch preamble.

Frames and pose format as in docs/conventions.md: a pose is ``T_object_gripper`` (4x4, metres).
"""

from __future__ import annotations

import hashlib

import mujoco
import numpy as np

from qdgset.errors import ConfigError
from qdgset.sim.protocol import Protocol


def pose_keys(poses: np.ndarray) -> np.ndarray:
    """A 63-bit integer per pose from its float64 bytes: the grasp's identity for noise streams."""
    poses = np.ascontiguousarray(poses, dtype=np.float64)
    keys = np.empty(len(poses), dtype=np.uint64)
    for i, p in enumerate(poses):
        keys[i] = int.from_bytes(hashlib.blake2b(p.tobytes(), digest_size=8).digest(), "little") >> 1
    return keys


def check_poses(poses: np.ndarray) -> np.ndarray:
    """Validate an (N,4,4) array of rigid transforms (raises ConfigError) and return it as float64."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim == 2 and poses.shape == (4, 4):
        poses = poses[None]
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ConfigError(f"poses must be an (N,4,4) array of transforms, got shape {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise ConfigError("poses contain NaN or infinite values")
    R = poses[:, :3, :3]
    err = np.abs(R @ np.transpose(R, (0, 2, 1)) - np.eye(3)).max(axis=(1, 2)) if len(poses) else np.zeros(0)
    bad = np.flatnonzero((err > 1e-5) | (np.linalg.det(R) < 0) | np.any(np.abs(poses[:, 3] - [0, 0, 0, 1]) > 1e-9, axis=1))
    if len(bad):
        raise ConfigError(f"{len(bad)} poses are not rigid transforms (first: index {bad[0]}); rotation must be orthonormal, last row 0 0 0 1")
    return poses


def slip(pose0: np.ndarray, pose: np.ndarray, tcp: float) -> np.ndarray:
    """How far (m) the object point that sat at the pad centre in ``pose0`` is from it in ``pose``.

    Poses are (n,3,4) ``[R | p]`` of the object in the hand frame. Sliding along the pads moves that
    point; turning about the axis through the pad centres does not.
    """
    c = np.array([0.0, 0.0, tcp])
    a = np.einsum("nji,nj->ni", pose0[:, :, :3], c - pose0[:, :, 3])  # the point, object frame
    return np.linalg.norm(np.einsum("nij,nj->ni", pose[:, :, :3], a) + pose[:, :, 3] - c, axis=1)


def mat2quat(R: np.ndarray) -> np.ndarray:
    """Quaternions (wxyz) of rotation matrices (n,3,3), exactly as MuJoCo computes them.

    ``mju_mat2Quat`` per matrix rather than scipy's vectorised conversion: the two differ in the
    last bit for about two thirds of the matrices, and a trial is chaotic enough for such a bit to
    flip a label; keeping MuJoCo's keeps every protocol's labels bit-identical to earlier releases.
    """
    R = np.ascontiguousarray(R, dtype=np.float64).reshape(-1, 9)
    quat = np.empty((len(R), 4))
    for i in range(len(R)):
        mujoco.mju_mat2Quat(quat[i], R[i])
    return quat


def object_qpos(poses: np.ndarray) -> np.ndarray:
    """Free-joint qpos (pos, quat wxyz) of the object in the gripper frame for each T_object_gripper."""
    R = poses[:, :3, :3]
    t = poses[:, :3, 3]
    Rt = np.transpose(R, (0, 2, 1))  # R_G_obj
    pos = -np.einsum("nij,nj->ni", Rt, t)
    return np.concatenate([pos, mat2quat(Rt)], axis=1)


def object_weights(protocol: Protocol, mass: float, poses: np.ndarray, mass_factor: np.ndarray | float = 1.0) -> np.ndarray | None:
    """The object's weight (N) in a trial's world frame (the gripper frame at its start) for each
    ``T_object_gripper``, ``mass`` (kg) times ``mass_factor``; None when the protocol has no gravity."""
    if protocol.gravity <= 0:
        return None
    g = protocol.gravity_vector(poses[:, :3, :3])
    return g * (float(mass) * np.asarray(mass_factor, dtype=float).reshape(-1, 1))


def prepare_batch(poses: np.ndarray, dr_trials: int | None, protocol: Protocol) -> tuple[np.ndarray, int]:
    """The checked (N,4,4) poses and the number of re-trials per success (``None`` → the protocol's)."""
    poses = check_poses(poses)
    ndr = protocol.dr_trials if dr_trials is None else int(dr_trials)
    if ndr < 0:
        raise ConfigError(f"dr_trials must be ≥ 0, got {ndr}")
    return poses, ndr
