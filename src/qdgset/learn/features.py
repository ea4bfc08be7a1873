"""What the grasp model sees: the object's surface around the hand, in the gripper frame
(docs/learning.md, "Input").

The mesh's surface is sampled once per object (``points`` points, area-weighted, seeded by the
mesh's own bytes so that an object always gives the same sample). For a grasp ``T_object_gripper``
the points are moved into the gripper frame and counted in a box grid around the closing region:
``x`` (closing) across the full opening plus a margin on each side, ``y`` across the pads, ``z``
(approach) from below the palm to beyond the fingertips. Each cell holds the surface area in it
(m², from the sample's area per point), scaled by the area of a full cell face so that the numbers
are of order one whatever the object's size. Three summary features follow: the surface area
between the pads (the part the fingers close on), the area inside the hand's body (a pose through
the object), and the share of the object's area in the grid. A gripper's own heights and opening
set the grid, so the same code serves every gripper.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass

import numpy as np
import trimesh

from qdgset.grippers.spec import GripperSpec


@dataclass(frozen=True)
class FeatureSpec:
    """The grid (cells along x, y, z) and the surface sample size; part of a model file."""

    nx: int = 10
    ny: int = 4
    nz: int = 10
    points: int = 1024
    margin: float = 0.01  # m beyond the open fingers along x, below the palm and past the tips along z
    half_y: float = 0.02  # m: the grid spans |y| <= half_y

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def size(self) -> int:
        return self.nx * self.ny * self.nz + 3


def surface_sample(mesh: trimesh.Trimesh, n: int) -> tuple[np.ndarray, float]:
    """(n,3) surface points (object frame) and the area (m²) each stands for; seeded by the mesh."""
    key = hashlib.sha256(np.ascontiguousarray(mesh.vertices, np.float64).tobytes()).digest()
    rng = np.random.default_rng(int.from_bytes(key[:8], "little"))
    tri = np.asarray(mesh.triangles)
    area = np.asarray(mesh.area_faces, dtype=np.float64)
    if len(tri) == 0 or area.sum() <= 0:
        raise ValueError("the mesh has no surface to sample")
    face = rng.choice(len(tri), size=int(n), p=area / area.sum())
    u, v = rng.random(int(n)), rng.random(int(n))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[face]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    return pts, float(area.sum()) / int(n)


class GraspFeaturizer:
    """Features (N, ``spec.size``) float32 of grasps on one object with one gripper."""

    def __init__(self, mesh: trimesh.Trimesh, gripper: GripperSpec, spec: FeatureSpec = FeatureSpec()) -> None:
        self.spec = spec
        self.gripper = gripper
        self.points, self.area_per_point = surface_sample(mesh, spec.points)
        self.total_area = self.area_per_point * len(self.points)
        half_x = 0.5 * gripper.max_opening + spec.margin
        self.lo = np.array([-half_x, -spec.half_y, gripper.palm_z - spec.margin])
        self.hi = np.array([half_x, spec.half_y, gripper.fingertip_z + spec.margin])
        self.cell = (self.hi - self.lo) / np.array([spec.nx, spec.ny, spec.nz])
        self.cell_face = float(self.cell[0] * self.cell[1])
        self._pad = (0.5 * gripper.max_opening, gripper.pad_z_min, gripper.pad_z_max)
        # float32 for the per-grasp work (a cell is millimetres wide; float32 resolves micrometres)
        self._points32 = self.points.astype(np.float32)
        self._lo32 = self.lo.astype(np.float32)
        self._inv_cell32 = (1.0 / self.cell).astype(np.float32)

    def __call__(self, poses: np.ndarray, chunk: int = 256) -> np.ndarray:
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        out = np.zeros((len(poses), self.spec.size), dtype=np.float32)
        for a in range(0, len(poses), chunk):
            out[a:a + chunk] = self._chunk(poses[a:a + chunk])
        return out

    def _chunk(self, poses: np.ndarray) -> np.ndarray:
        s = self.spec
        R, t = poses[:, :3, :3].astype(np.float32), poses[:, :3, 3].astype(np.float32)
        pg = np.matmul(self._points32[None] - t[:, None], R)  # (n, m, 3) in the gripper frame: R^T (p - t)
        q = (pg - self._lo32) * self._inv_cell32
        inside = np.all((q >= 0) & (q < np.array([s.nx, s.ny, s.nz])), axis=2)
        idx = q.astype(np.int64)  # floor for the inside points (q >= 0)
        ncell = s.nx * s.ny * s.nz
        flat = (idx[..., 0] * s.ny + idx[..., 1]) * s.nz + idx[..., 2] + (np.arange(len(poses)) * ncell)[:, None]
        grid = np.bincount(flat[inside], minlength=len(poses) * ncell).reshape(len(poses), ncell)
        scale = self.area_per_point / self.cell_face
        half_open, z0, z1 = self._pad
        across = (np.abs(pg[..., 0]) <= half_open) & (np.abs(pg[..., 1]) <= s.half_y)
        between = across & (pg[..., 2] >= z0) & (pg[..., 2] <= z1)
        hand = across & (pg[..., 2] < self.gripper.palm_z)
        extra = np.stack([between.sum(1) * scale, hand.sum(1) * scale, inside.sum(1) / len(self.points)], axis=1)
        return np.concatenate([grid * scale, extra], axis=1)
