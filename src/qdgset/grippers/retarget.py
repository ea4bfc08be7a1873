"""Grasps of one gripper as starting poses for another (docs/grippers.md, "Transfer between grippers").

:func:`map_poses` aligns the two grasp frames at the pad centre: gripper B's pad centre goes where
A's was, with the same approach and closing axes, so B closes on the same object points A did.
Given the object's mesh, grasps whose width along the closing axis (measured through A's pad
centre) exceeds B's opening are dropped; the rest are evaluated once by B's trial, which opens B's
fingers fully as every trial does.
"""

from __future__ import annotations

import numpy as np

from qdgset.grippers.spec import GripperSpec
from qdgset.grippers.load import BUILTIN, load_gripper
from qdgset.grippers.spec import spec_from_json


def file_gripper(run: dict) -> GripperSpec:
    """The gripper a grasp file was made with, from its ``run/`` attributes (no record: the Panda)."""

    name = run.get("gripper")
    if not name:
        return load_gripper(None)
    if run.get("gripper_json"):
        spec = spec_from_json(str(run["gripper_json"]))
        if name in BUILTIN and load_gripper(name).digest == spec.digest:
            return load_gripper(name)
        return spec
    return load_gripper(name)


def grasp_widths(poses: np.ndarray, gripper: GripperSpec, mesh) -> np.ndarray:
    """Width (m) of ``mesh`` along each pose's closing axis through its pad centre, seen from
    outside the open hand; NaN where the line misses the object."""
    import trimesh

    poses = np.asarray(poses, float)
    x = poses[:, :3, 0]
    tcp = poses[:, :3, 3] + poses[:, :3, 2] * gripper.tcp_z
    reach = 0.5 * gripper.max_opening + 0.01
    ray = trimesh.ray.ray_triangle.RayMeshIntersector(mesh)
    out = np.full(len(poses), np.nan)
    hits = []
    for sign in (1.0, -1.0):
        origins = tcp + sign * reach * x
        loc, idx, _ = ray.intersects_location(origins, -sign * x, multiple_hits=False)
        d = np.full(len(poses), np.nan)
        d[idx] = np.einsum("ij,ij->i", loc - origins[idx], -sign * x[idx])
        hits.append(d)
    both = np.isfinite(hits[0]) & np.isfinite(hits[1])
    out[both] = 2 * reach - hits[0][both] - hits[1][both]
    return out


def map_poses(poses: np.ndarray, source: GripperSpec, target: GripperSpec, mesh=None, collides=None,
              step: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    """(``T_object_gripper`` of ``target`` (k,4,4), indices kept (k,)) for ``source``'s poses (n,4,4).

    Each pose keeps its rotation and is moved along its approach axis by ``source.tcp_z -
    target.tcp_z``, so both pad centres coincide. With ``mesh`` (object frame), poses whose width
    through the pad centre is wider than ``target``'s opening are dropped. With ``collides`` (the
    target's collision query, e.g. :meth:`qdgset.sim.trial.Evaluator.collides`: no simulation), a
    pose whose open hand cuts into the object is backed off along its approach axis in ``step``
    increments, by at most the finger depth the target lacks, to the first clear one: a hand with
    shorter fingers grips the same object points nearer its fingertips.
    """
    poses = np.asarray(poses, float).reshape(-1, 4, 4)
    out = poses.copy()
    out[:, :3, 3] += poses[:, :3, 2] * (source.tcp_z - target.tcp_z)
    keep = np.arange(len(poses))
    if mesh is not None and len(poses):
        w = grasp_widths(poses, source, mesh)
        keep = np.flatnonzero(~(w > target.max_opening))
    out = out[keep]
    lack = (source.tcp_z - source.palm_z) - (target.tcp_z - target.palm_z)
    if collides is not None and len(out) and lack > 0:
        todo = np.flatnonzero(collides(out))
        for k in range(1, int(np.ceil(lack / step - 1e-9)) + 1):
            if not len(todo):
                break
            trial = out[todo].copy()
            trial[:, :3, 3] -= trial[:, :3, 2] * min(k * step, lack)
            clear = ~collides(trial)
            out[todo[clear]] = trial[clear]
            todo = todo[~clear]
    return out, keep
