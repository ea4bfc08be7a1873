"""The Franka Emika Panda hand, free-floating, in the ACRONYM gripper frame (docs/conventions.md).

Gripper frame ``G``: origin at the hand base (flange side), ``+z`` the approach direction, the two
fingers closing along ``±x``. The shipped meshes (``pybullet_data/franka_panda/meshes``, the
``panda_hand`` link of Franka's URDF) move the fingers along the hand's ``y``; we rotate them by
-90° about ``z`` so that they move along ``x`` as ACRONYM's Franka gripper does.

Offsets (metres, in ``G``; measured off the collision meshes, tested in tests/grippers):

- finger joints (prismatic, 0–0.04 m each, 0 = closed): ``z = 0.0584``
- finger pads (flat inner faces): ``z = 0.0946 .. 0.1121``; pad centre (Franka's TCP) ``z = 0.1034``
- fingertips: ``z = 0.1122``
- palm (top of the hand body between the fingers): ``z = 0.0660``
- the hand body spans ``x ±0.032``, ``y ±0.104`` (in ``G``: ``x ±0.104``, ``y ±0.032``).

Dynamics: the real hand is one motor driving both fingers symmetrically through a rack, 70 N
continuous grasp force (140 N peak), 0.05 m/s per finger. We model that as two prismatic joints tied by
an equality constraint and one force-limited position actuator on their sum (the opening width).
Masses: hand 0.73 kg, each finger 0.015 kg (Franka's published values), inertias from boxes of the
meshes' extents (the URDF's 0.1 kg·m² finger inertias are not physical and are not used).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FINGER_JOINT_Z = 0.0584
PAD_Z_MIN = 0.0946
PAD_Z_MAX = 0.1121
TCP_Z = 0.1034
FINGERTIP_Z = 0.1122
PALM_Z = 0.0660
MAX_FINGER = 0.04
MAX_OPENING = 2 * MAX_FINGER
GRASP_FORCE_N = 70.0
HAND_MASS = 0.73
FINGER_MASS = 0.015

#: Rotation taking the shipped meshes' frame (fingers along y) into the ACRONYM gripper frame (fingers along x).
R_G_MESH = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def meshes_dir() -> Path:
    """Folder of the Franka hand meshes shipped by pip's ``pybullet`` (offline, Apache-2.0)."""
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / "franka_panda" / "meshes"


@dataclass(frozen=True)
class HandGeometry:
    """Convex collision geometry of the hand in the gripper frame ``G`` (metres).

    ``hand`` is the hand body's hull; ``finger_left``/``finger_right`` are the finger hulls in each
    finger's own body frame (body origin at the joint, ``z = FINGER_JOINT_Z``, finger fully closed).
    The left finger opens towards ``+x``, the right one towards ``-x``.
    """

    hand: np.ndarray
    finger_left: np.ndarray
    finger_right: np.ndarray
    hand_faces: np.ndarray
    finger_left_faces: np.ndarray
    finger_right_faces: np.ndarray


def _load_hull(path: Path, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    mesh = trimesh.load(str(path), force="mesh", process=True)
    hull = mesh.convex_hull
    return np.asarray(hull.vertices) @ rotation.T, np.asarray(hull.faces)


@functools.lru_cache(maxsize=1)
def hand_geometry() -> HandGeometry:
    """Load and convex-hull the collision meshes, rotated into ``G`` (cached per process)."""
    d = meshes_dir() / "collision"
    hand_v, hand_f = _load_hull(d / "hand.obj", R_G_MESH)
    left_v, left_f = _load_hull(d / "finger.obj", R_G_MESH)
    # The right finger is the left one turned by 180° about z (as in Franka's URDF).
    rz180 = np.diag([-1.0, -1.0, 1.0])
    right_v, right_f = _load_hull(d / "finger.obj", rz180 @ R_G_MESH)
    return HandGeometry(hand_v, left_v, right_v, hand_f, left_f, right_f)


def box_inertia(mass: float, extents: np.ndarray) -> np.ndarray:
    """Principal moments (kg·m²) of a solid box of the given extents (m)."""
    a, b, c = (float(x) for x in extents)
    return mass / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])


def finger_points(width: float) -> np.ndarray:
    """Pad centres of both fingers in ``G`` for an opening ``width`` (m): rows left, right."""
    half = 0.5 * float(width)
    return np.array([[half, 0.0, TCP_Z], [-half, 0.0, TCP_Z]])


def grasp_pose(tcp: np.ndarray, approach: np.ndarray, closing: np.ndarray, tcp_z: float = TCP_Z) -> np.ndarray:
    """``T_object_gripper`` whose pad centre sits at ``tcp`` (object frame, m).

    ``approach`` is the gripper's +z in the object frame; ``closing`` the direction the fingers close
    along (made orthogonal to ``approach``). ``tcp_z`` is how far along +z the point ``tcp`` lies
    from the hand base (default: the pad centre).
    """
    z = np.asarray(approach, dtype=float)
    z = z / np.linalg.norm(z)
    x = np.asarray(closing, dtype=float)
    x = x - z * np.dot(x, z)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = np.asarray(tcp, dtype=float) - z * tcp_z
    return T
