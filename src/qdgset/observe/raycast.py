"""Exact depth images by ray casting the object's triangles with Embree (through ``embreex``, the
binding trimesh uses), on the CPU, with no OpenGL or display (docs/observations.md, "Ray engine").

One ray per pixel centre, cast only inside the image rectangle that the object's bounding box
projects to (the rest of the image cannot hit it). A ray's direction is the camera-frame
``((col - cx)/fx, (row - cy)/fy, 1)`` turned into the object frame, so the distance Embree returns
along it is the pixel's depth. Embree computes in float32: depth errors are far below 1 µm at the
distances a render uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from qdgset.observe.camera import Intrinsics


@dataclass
class DepthImage:
    """One view's exact render: ``depth`` (H,W) float32 metres (0 where the ray misses: the mask is
    ``depth > 0``), the hit
    pixels' rows/cols, their camera-frame points (n,3) and the mesh's face normals there, in the
    camera frame (n,3)."""

    depth: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    points: np.ndarray
    normals: np.ndarray


class Raycaster:
    """Ray casts one mesh (object mesh frame, m); build once, render many views."""

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        if len(mesh.faces) == 0:
            raise ValueError("the mesh has no faces")
        self.mesh = mesh
        self._scene = rtcore_scene.EmbreeScene()
        TriangleMesh(self._scene, np.ascontiguousarray(mesh.vertices[mesh.faces], dtype=np.float32))
        self._normals = np.asarray(mesh.face_normals, dtype=np.float64)
        self._corners = trimesh.bounds.corners(mesh.bounds)

    def _window(self, intr: Intrinsics, T_oc: np.ndarray) -> tuple[slice, slice] | None:
        """Rows and columns the bounding box can cover (None: not in front of the camera)."""
        R, t = T_oc[:3, :3], T_oc[:3, 3]
        pc = (self._corners - t) @ R
        if np.all(pc[:, 2] <= 0):
            return None
        if np.any(pc[:, 2] <= 1e-9):  # the camera is inside the box's extent: every pixel may hit
            return slice(0, intr.height), slice(0, intr.width)
        uv = intr.project(pc)
        c0, r0 = np.floor(uv.min(axis=0)).astype(int) - 1
        c1, r1 = np.ceil(uv.max(axis=0)).astype(int) + 2
        r0, c0 = max(r0, 0), max(c0, 0)
        r1, c1 = min(r1, intr.height), min(c1, intr.width)
        if r0 >= r1 or c0 >= c1:
            return None
        return slice(r0, r1), slice(c0, c1)

    def render(self, intr: Intrinsics, T_object_camera: np.ndarray) -> DepthImage:
        """The exact depth image of the mesh seen from ``T_object_camera`` (OpenCV convention)."""
        T = np.asarray(T_object_camera, dtype=np.float64)
        depth = np.zeros((intr.height, intr.width), dtype=np.float32)
        empty = DepthImage(depth, np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 3)))
        win = self._window(intr, T)
        if win is None:
            return empty
        rr, cc = np.mgrid[win[0], win[1]]
        rows, cols = rr.ravel(), cc.ravel()
        d_cam = intr.ray_directions(rows, cols)
        R = T[:3, :3]
        origins = np.broadcast_to(T[:3, 3].astype(np.float32), (len(rows), 3))
        hit = self._scene.run(np.ascontiguousarray(origins), np.ascontiguousarray((d_cam @ R.T).astype(np.float32)),
                              output=1)
        ok = hit["geomID"] >= 0
        t = hit["tfar"][ok].astype(np.float64)
        rows, cols = rows[ok], cols[ok]
        depth[rows, cols] = t
        points = d_cam[ok] * t[:, None]
        normals = self._normals[hit["primID"][ok]] @ R  # object -> camera frame
        return DepthImage(depth, rows, cols, points, normals)
