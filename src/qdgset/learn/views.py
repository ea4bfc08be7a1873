"""The camera-view input of a grasp model (docs/learning.md, "Camera views").

A model with ``FeatureSpec(input="view")`` sees what a depth camera sees of the object instead of
its whole mesh: per object, ``spec.views`` seeded views are rendered as ``qdgset render`` renders
them (:class:`qdgset.observe.ViewSettings`' defaults: 640 x 480 pixels, 60° horizontal field of
view, the object's bounding sphere spanning 0.6 of the image height, directions on the whole
sphere, no sensor noise), and each grasp is featurised on the partial point cloud of one of them.
Which one is drawn from the pose's own bytes, so a pose sees the same view whatever batch it comes
in. Each point stands for the area of its pixel's footprint on the surface
(:func:`qdgset.learn.features.view_areas`), so the cells hold visible surface area, the same
quantity as a mesh model's.

On a robot, :meth:`qdgset.learn.model.GraspModel.score_cloud` takes the camera's own cloud.
"""

from __future__ import annotations

import numpy as np
import trimesh

from qdgset.grippers.spec import GripperSpec
from qdgset.learn.features import FeatureSpec, GraspFeaturizer, view_areas
from qdgset.observe.views import ViewSet, ViewSettings, render_views


def view_settings(spec: FeatureSpec) -> ViewSettings:
    """The views a view model's objects are rendered with (seed 0, the defaults otherwise)."""
    return ViewSettings(views=int(spec.views))


def pose_views(poses: np.ndarray, views: int) -> np.ndarray:
    """(N,) the view (0 .. views-1) each ``T_object_gripper`` pose (N,4,4) is featurised on: a hash
    of the pose's own twelve float64 entries, independent of its batch and position."""
    p = np.ascontiguousarray(np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)[:, :3, :])
    u = p.reshape(len(p), 12).view(np.uint64)
    h = np.full(len(p), 0x9E3779B97F4A7C15, dtype=np.uint64)
    with np.errstate(over="ignore"):
        for j in range(12):  # splitmix64-style mixing, one entry at a time
            h = (h ^ u[:, j]) * np.uint64(0xBF58476D1CE4E5B9)
            h ^= h >> np.uint64(31)
    return (h % np.uint64(int(views))).astype(np.int64)


def view_cloud(views: ViewSet, v: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """View ``v``'s points and normals moved into the object's mesh frame (m) and the area (m²)
    each stands for."""
    pts = views.view_points(v).astype(np.float64)
    nrm = views.normals[views.offsets[v]:views.offsets[v + 1]].astype(np.float64)
    intr = views.intrinsics
    T = views.T_object_camera[v]
    return pts @ T[:3, :3].T + T[:3, 3], nrm @ T[:3, :3].T, view_areas(pts, nrm, intr.fx, intr.fy)


def grasp_features(mesh: trimesh.Trimesh, gripper: GripperSpec, spec: FeatureSpec, poses: np.ndarray) -> np.ndarray:
    """Features (N, spec.size) of ``T_object_gripper`` poses (N,4,4) on ``mesh`` (its frame, m): on
    the mesh's surface sample (``input="mesh"``) or on one rendered view per pose (``"view"``)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    if spec.input == "mesh":
        return GraspFeaturizer(mesh, gripper, spec)(poses)
    out = np.zeros((len(poses), spec.size), dtype=np.float32)
    if len(poses) == 0:
        return out
    views = render_views(mesh, view_settings(spec))
    which = pose_views(poses, len(views))
    for v in np.unique(which):
        rows = np.flatnonzero(which == v)
        out[rows] = GraspFeaturizer.from_cloud(*view_cloud(views, int(v)), gripper, spec)(poses[rows])
    return out
