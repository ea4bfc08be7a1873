"""Gripper markers in the gripper frame (docs/conventions.md) and their placement at grasp poses.

The glyph is ACRONYM's familiar line drawing of the hand: a stem from the hand base (origin)
to the palm, a palm bar along ``x`` at ``z = palm_z`` and one line per finger from the palm up to
the fingertips (``z = fingertip_z``) at ``x = ±opening/2``. ``gripper`` (a
:class:`~qdgset.grippers.spec.GripperSpec`, docs/grippers.md) gives those heights and hulls; the
Panda's by default.
"""

from __future__ import annotations

import numpy as np

from qdgset.grippers import panda


def glyph_segments(opening: float = panda.MAX_OPENING, gripper=None) -> np.ndarray:
    """The glyph's 4 line segments in the gripper frame, (4, 2, 3) metres."""
    h = 0.5 * float(opening)
    z0, z1 = (panda.PALM_Z, panda.FINGERTIP_Z) if gripper is None else (gripper.palm_z, gripper.fingertip_z)
    return np.array(
        [
            [[0.0, 0.0, 0.0], [0.0, 0.0, z0]],  # stem
            [[-h, 0.0, z0], [h, 0.0, z0]],  # palm bar
            [[h, 0.0, z0], [h, 0.0, z1]],  # left finger (+x)
            [[-h, 0.0, z0], [-h, 0.0, z1]],  # right finger (-x)
        ]
    )


def transform_points(transforms: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (..., 3) in the gripper frame mapped by each of (N,4,4) poses: (N, ..., 3)."""
    t = np.asarray(transforms, dtype=float)
    p = np.asarray(points, dtype=float)
    flat = p.reshape(-1, 3)
    out = np.einsum("nij,mj->nmi", t[:, :3, :3], flat) + t[:, None, :3, 3]
    return out.reshape((t.shape[0],) + p.shape)


def placed_segments(transforms: np.ndarray, opening: float = panda.MAX_OPENING, gripper=None) -> np.ndarray:
    """Glyph segments of every pose in the object frame, (N*4, 2, 3)."""
    seg = transform_points(transforms, glyph_segments(opening, gripper))  # (N, 4, 2, 3)
    return seg.reshape(-1, 2, 3)


def hand_meshes(opening: float = panda.MAX_OPENING, gripper=None) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """Convex hulls of the hand body and both fingers in the gripper frame, at ``opening`` (m):
    ``[(vertices, faces, part)]`` with part ``hand``, ``finger_left``, ``finger_right``."""
    if gripper is not None:
        q = gripper.q_for_opening(float(opening))
        left, right = gripper.fingers_at(q)
        g = gripper.geometry
        out = [(np.asarray(g.hand), np.asarray(g.hand_faces), "hand"),
               (left, np.asarray(g.finger_left_faces), "finger_left"),
               (right, np.asarray(g.finger_right_faces), "finger_right")]
        for k in gripper.knuckles_at(q):
            from scipy.spatial import ConvexHull

            out.append((k, np.asarray(ConvexHull(k).simplices), "hand"))
        return out
    g = panda.hand_geometry()
    h = 0.5 * float(opening)
    left = g.finger_left + np.array([h, 0.0, panda.FINGER_JOINT_Z])
    right = g.finger_right + np.array([-h, 0.0, panda.FINGER_JOINT_Z])
    return [
        (np.asarray(g.hand), np.asarray(g.hand_faces), "hand"),
        (left, np.asarray(g.finger_left_faces), "finger_left"),
        (right, np.asarray(g.finger_right_faces), "finger_right"),
    ]


def quality_colors(quality: np.ndarray, *, cmap: str = "plasma", lo: float = 0.0, hi: float = 0.9,
                   nan_color: tuple[float, float, float] = (0.55, 0.55, 0.55)) -> np.ndarray:
    """RGB in [0, 1] (N, 3) for qualities in [0, 1]; NaN (not measured) gets ``nan_color``.

    The colour map is cut at ``hi`` so that the best grasps stay visible on a white background
    ("the hotter the better", as in the paper's archive figures).
    """
    import matplotlib

    q = np.asarray(quality, dtype=float)
    cm = matplotlib.colormaps[cmap]
    rgb = np.asarray(cm(lo + (hi - lo) * np.clip(np.nan_to_num(q, nan=0.0), 0.0, 1.0)))[..., :3]
    rgb[~np.isfinite(q)] = nan_color
    return rgb


def colormap(cmap: str = "plasma", lo: float = 0.0, hi: float = 0.9):
    """The truncated colour map of :func:`quality_colors` (for colour bars)."""
    import matplotlib
    from matplotlib.colors import ListedColormap

    cm = matplotlib.colormaps[cmap]
    return ListedColormap(cm(np.linspace(lo, hi, 256)), name=f"{cmap}_cut")
