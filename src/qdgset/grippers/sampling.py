"""Simple pose samplers around a mesh, for demos, benchmarks and tests (not a search method).

:func:`demo_poses` places the Panda's pad centre a little inside random surface points, approaching
along a tilted inward normal: a mix of invalid, missed and held grasps, which is what a demo or an
engine benchmark wants. The search's samplers (uniform, surface-normal, antipodal, polar) live in
:mod:`qdgset.search.baselines`.

This module sits in the grippers layer (it needs the gripper frame and ``trimesh`` only), so the
CLI, the benchmarks and the tests can all use it without importing one another.
"""

from __future__ import annotations

import numpy as np

from qdgset.grippers import panda


def demo_poses(mesh, n: int, rng: np.random.Generator, gripper=None) -> np.ndarray:
    """``n`` poses ``T_object_gripper`` (n,4,4) around ``mesh``: the pad centre up to 3.5 cm inside
    a surface point, the approach axis along the inward normal turned by a random rotation (rotation
    vector with σ = 0.35 rad per component), the closing axis random about it.

    Deterministic given ``rng``'s state. ``gripper``: a :class:`~qdgset.grippers.spec.GripperSpec`
    whose pad centre is placed (default the Panda's).
    """
    import trimesh
    from scipy.spatial.transform import Rotation

    pts, fid = trimesh.sample.sample_surface(mesh, n, seed=int(rng.integers(2**31)))
    normals = mesh.face_normals[fid]
    tilt = Rotation.from_rotvec(rng.normal(0.0, 0.35, (n, 3))).as_matrix()
    approach = np.einsum("nij,nj->ni", tilt, -normals)
    closing = np.cross(approach, rng.normal(size=(n, 3)))
    depth = rng.uniform(0.0, 0.035, n)
    tcp_z = panda.TCP_Z if gripper is None else gripper.tcp_z
    return np.stack([panda.grasp_pose(p + a * d, a, c, tcp_z=tcp_z) for p, a, c, d in zip(pts, approach, closing, depth)])
