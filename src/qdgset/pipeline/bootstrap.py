"""Grasp transfer (QDGset's bootstrapping): a core object's success archive seeds its augmentations.

An augmentation scales the core mesh by ``D = diag(a1, a2, a3)`` about the centre ``c`` of its
bounding box, in the core's mesh frame (:mod:`qdgset.objects.augment`). A grasp is carried over so
that it *follows the deformation*: the pad centre (the gripper's TCP, at ``z = tcp_z`` along the
gripper's approach axis) moves with the surface, the orientation is kept::

    p  = t + tcp_z · R e_z          (pad centre of the core grasp, object frame)
    p' = c + D (p − c)              (where that point goes on the augmented object)
    R' = R,  t' = p' − tcp_z · R e_z

Keeping ``R`` keeps the pose rigid (``D`` is not a rotation, so the frame itself cannot be mapped
through it); moving the pad centre keeps the fingers around the same part of the object: on a box
stretched along the closing axis the grasp stays centred, it is the opening width that changes.
Carrying the pose over unchanged (the reference's choice) would leave most grasps of a shrunk or
stretched object hanging in the air or inside it.

The transferred poses are then evaluated once on the augmented object as the initial population of
a search (:func:`qdgset.pipeline.searching.run_object_search`), which stops right after it (the
paper's protocol) or goes on for ``continue_budget`` more trials. A transfer *succeeds* when at
least ``threshold`` (500 in the paper) grasps carry over, i.e. succeed on the augmented object.
"""

from __future__ import annotations

import numpy as np



def transfer_poses(poses: np.ndarray, factors, center, *, tcp_z: float) -> np.ndarray:
    """Map (N,4,4) ``T_object_gripper`` of a core object onto its augmentation ``D = diag(factors)``
    about ``center``: the pad centre (``tcp_z`` m along the approach axis: the gripper's
    ``GripperSpec.tcp_z``) follows ``p' = c + D (p − c)``, the orientation is kept."""
    P = np.array(poses, dtype=np.float64, copy=True).reshape(-1, 4, 4)
    d = np.asarray(factors, dtype=np.float64).reshape(3)
    c = np.asarray(center, dtype=np.float64).reshape(3)
    if len(P) == 0:
        return P
    z = P[:, :3, 2]
    tcp = P[:, :3, 3] + tcp_z * z
    tcp2 = c + (tcp - c) * d
    P[:, :3, 3] = tcp2 - tcp_z * z
    return P


def transfer_summary(success: np.ndarray, n_transferred: int, threshold: int) -> dict:
    """``transferred`` (poses tried), ``carried_over`` (successes), ``rate``, ``success`` (≥ threshold)."""
    s = int(np.asarray(success, dtype=bool).sum())
    return {
        "transferred": int(n_transferred),
        "carried_over": s,
        "rate": float(s / n_transferred) if n_transferred else 0.0,
        "threshold": int(threshold),
        "success": bool(s >= threshold),
    }
