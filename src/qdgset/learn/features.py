"""What the grasp model sees: the object's surface around the hand, in the gripper frame
(docs/learning.md, "Input").

The mesh's surface is sampled once per object (``points`` points, area-weighted, seeded by the
mesh's own bytes so that an object always gives the same sample). For a grasp ``T_object_gripper``
the points are moved into the gripper frame and counted in a box grid around the closing region:
``x`` (closing) across the full opening plus a margin on each side, ``y`` across the pads, ``z``
(approach) from below the palm to beyond the fingertips. Each cell holds the surface area in it
(m², from the sample's area per point), scaled by the area of a full cell face so that the numbers
are of order one whatever the object's size; a second channel holds the same area weighted by
``(n . x)²``, n the surface normal and x the closing axis: how squarely that surface faces the pads
(``FeatureSpec.normals``; model files made before it have only the first channel and still load).
Three summary features follow: the surface area between the pads (the part the fingers close on),
the area inside the hand's body (a pose through the object), and the share of the object's area in
the grid. Then the object as a whole, seen from the hand (``FeatureSpec.context``): its centre of
mass in the gripper frame (m; the lever arm of gravity and of the shakes about the pads), the
extent of its surface along each gripper axis (min and max, m; how much of the object lies outside
the grid) and the direction of gravity in the gripper frame (the trial's gravity acts along the
mesh frame's -z, docs/protocols.md, so a grasp from above and one from below differ); they are
off by default (measured: docs/learning.md). A gripper's own heights and opening set the grid, so
the same code serves every gripper.

A point cloud can stand in for the mesh (:meth:`GraspFeaturizer.from_cloud`: a camera view's
partial cloud, :mod:`qdgset.learn.views`): each point then carries the surface area it stands for
(:func:`view_areas` for a depth image), and the cells sum those areas instead of counting points.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass

import numpy as np
import trimesh

from qdgset.errors import ConfigError
from qdgset.grippers.spec import GripperSpec

#: What a model's surface points come from (``FeatureSpec.input``).
INPUTS = ("mesh", "view")


@dataclass(frozen=True)
class FeatureSpec:
    """The grid (cells along x, y, z) and the surface sample size; part of a model file."""

    nx: int = 10
    ny: int = 4
    nz: int = 10
    points: int = 1024
    margin: float = 0.01  # m beyond the open fingers along x, below the palm and past the tips along z
    half_y: float = 0.02  # m: the grid spans |y| <= half_y
    normals: bool = True  # a second channel per cell: the area weighted by (n . x)², how squarely the surface faces the pads
    # 12 more: the centre of mass and gravity's direction in the gripper frame, the surface's extent.
    # Off by default: they raise the held-out ROC AUC pooled over objects but lower it within each
    # object, and the learned bootstrap ranks poses of one object (docs/learning.md, "Input")
    context: bool = False
    # what the surface is: "mesh" (a sample of the whole mesh) or "view" (the partial point cloud of
    # one seeded camera view of the object, of ``views`` rendered per object; docs/learning.md, "Camera views")
    input: str = "mesh"
    views: int = 8

    def __post_init__(self) -> None:
        if self.input not in INPUTS:
            raise ConfigError(f"unknown model input {self.input!r}; known: {', '.join(INPUTS)}")
        if int(self.views) < 1:
            raise ConfigError(f"a view model needs at least one view per object, got {self.views}")

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def grid_size(self) -> int:
        """The grid's columns (every channel): the first summary feature, the between-pads area, follows them."""
        return self.nx * self.ny * self.nz * (2 if self.normals else 1)

    @property
    def size(self) -> int:
        return self.grid_size + 3 + (12 if self.context else 0)


def centre_of_mass(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """(3,) the centre of mass of a uniform solid (object frame, m) when the mesh encloses a volume,
    else the centroid of the surface sample ``points`` (a scan with holes has no interior to weigh)."""
    try:
        if mesh.is_watertight and abs(float(mesh.volume)) > 1e-12:
            c = np.asarray(mesh.center_mass, dtype=np.float64)
            if np.all(np.isfinite(c)):
                return c
    except (ValueError, FloatingPointError):
        pass
    return np.asarray(points, dtype=np.float64).mean(axis=0)


def surface_sample(mesh: trimesh.Trimesh, n: int) -> tuple[np.ndarray, float, np.ndarray]:
    """(n,3) surface points (object frame), the area (m²) each stands for and the (n,3) unit normals
    of the faces they lie on; seeded by the mesh."""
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
    return pts, float(area.sum()) / int(n), np.asarray(mesh.face_normals, dtype=np.float64)[face]


def view_areas(points_camera: np.ndarray, normals_camera: np.ndarray, fx: float, fy: float) -> np.ndarray:
    """(n,) the surface area (m²) each point of a depth image stands for: its pixel's footprint at
    its depth, ``z² / (fx fy)``, over the cosine between its ray and its surface normal (floored at
    0.2, so a grazing pixel counts at most 5 times its footprint). Camera frame (+z forward), m;
    focal lengths in pixels."""
    p = np.asarray(points_camera, dtype=np.float64).reshape(-1, 3)
    n = np.asarray(normals_camera, dtype=np.float64).reshape(-1, 3)
    cos = np.abs(np.einsum("ij,ij->i", p, n)) / np.maximum(np.linalg.norm(p, axis=1), 1e-12)
    return p[:, 2] ** 2 / (float(fx) * float(fy)) / np.maximum(cos, 0.2)


def cloud_sample(points: np.ndarray, normals: np.ndarray, areas: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """At most ``n`` of a cloud's points (a sample without replacement seeded by the number of
    points, so that one cloud gives the same sample in any frame), their normals and areas, the
    areas scaled so that the sample keeps the cloud's total. Points that are not finite, or whose
    normal or area is not (a depth camera's missing pixels), are left out first."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    nr = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    a = np.asarray(areas, dtype=np.float64).reshape(-1)
    if not (len(p) == len(nr) == len(a)):
        raise ConfigError(f"a cloud needs as many normals and areas as points, got {len(p)}, {len(nr)}, {len(a)}")
    ok = np.isfinite(p).all(axis=1) & np.isfinite(nr).all(axis=1) & np.isfinite(a) & (a >= 0)
    if not ok.all():
        p, nr, a = p[ok], nr[ok], a[ok]
    if len(p) <= n:
        return p, nr, a
    keep = np.sort(np.random.default_rng([len(p), 0xC10D]).choice(len(p), int(n), replace=False))
    return p[keep], nr[keep], a[keep] * (a.sum() / max(a[keep].sum(), 1e-300))


class GraspFeaturizer:
    """Features (N, ``spec.size``) float32 of grasps on one object with one gripper."""

    def __init__(self, mesh: trimesh.Trimesh, gripper: GripperSpec, spec: FeatureSpec = FeatureSpec()) -> None:
        points, area, normals = surface_sample(mesh, spec.points)
        self._setup(gripper, spec, points, normals, area, centre_of_mass(mesh, points) if spec.context else None)

    @classmethod
    def from_cloud(cls, points: np.ndarray, normals: np.ndarray, areas: np.ndarray, gripper: GripperSpec,
                   spec: FeatureSpec = FeatureSpec(input="view")) -> "GraspFeaturizer":
        """The features of grasps on a point cloud instead of a mesh: ``points`` (n,3) in the poses'
        frame (m), their unit ``normals`` and the surface ``areas`` (m²) they stand for (a depth
        image's: :func:`view_areas`); at most ``spec.points`` of them are used (:func:`cloud_sample`).
        The centre of mass of the context features is then the points' centroid."""
        p, n, a = cloud_sample(points, normals, areas, spec.points)
        self = cls.__new__(cls)
        self._setup(gripper, spec, p, n, a, (p.mean(axis=0) if len(p) else np.zeros(3)) if spec.context else None)
        return self

    def _setup(self, gripper: GripperSpec, spec: FeatureSpec, points: np.ndarray, normals: np.ndarray,
               area: float | np.ndarray, com: np.ndarray | None) -> None:
        """``area``: the area each point stands for, one number (a mesh's even sample) or one per point (a cloud)."""
        self.spec = spec
        self.gripper = gripper
        self.points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        self._normals32 = np.asarray(normals).astype(np.float32)
        if np.ndim(area) == 0:
            self.area_per_point, self._weights = float(area), None
            self.total_area = self.area_per_point * len(self.points)
        else:  # counts become sums of areas: the scale below is then per m² rather than per point
            self.area_per_point, self._weights = 1.0, np.asarray(area, dtype=np.float64)
            self.total_area = float(self._weights.sum())
        half_x = 0.5 * gripper.max_opening + spec.margin
        self.lo = np.array([-half_x, -spec.half_y, gripper.palm_z - spec.margin])
        self.hi = np.array([half_x, spec.half_y, gripper.fingertip_z + spec.margin])
        self.cell = (self.hi - self.lo) / np.array([spec.nx, spec.ny, spec.nz])
        self.cell_face = float(self.cell[0] * self.cell[1])
        self._pad = (0.5 * gripper.max_opening, gripper.pad_z_min, gripper.pad_z_max)
        # per-grasp work in float32 on points centred on their mean (a cell is millimetres wide;
        # float32 resolves micrometres at the size of an object)
        self._centre = self.points.mean(axis=0) if len(self.points) else np.zeros(3)
        self.com = com
        self._points32 = (self.points - self._centre).astype(np.float32)
        self._inv_cell = 1.0 / self.cell
        self._dims = np.array([spec.nx, spec.ny, spec.nz], dtype=np.float32)
        # the hand's own regions in cell units of the grid: across the pads (x), between the pads (z), below the palm
        self._across_x = ((-half_x + spec.margin - self.lo[0]) * self._inv_cell[0],
                          (half_x - spec.margin - self.lo[0]) * self._inv_cell[0])
        self._between_z = ((gripper.pad_z_min - self.lo[2]) * self._inv_cell[2],
                           (gripper.pad_z_max - self.lo[2]) * self._inv_cell[2])
        self._palm_q = (gripper.palm_z - self.lo[2]) * self._inv_cell[2]

    def __call__(self, poses: np.ndarray, chunk: int = 256) -> np.ndarray:
        """Features (N, spec.size) of ``T_object_gripper`` poses (N,4,4), object frame, metres."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        out = np.zeros((len(poses), self.spec.size), dtype=np.float32)
        if len(self.points) == 0:  # a view that saw nothing of the object: no surface anywhere
            return out
        for a in range(0, len(poses), chunk):
            out[a:a + chunk] = self._chunk(poses[a:a + chunk])
        return out

    def _chunk(self, poses: np.ndarray) -> np.ndarray:
        """One batch: every point's grid coordinates (cell units) by one matrix product, then only
        the points near the hand (inside the grid, or below the palm across the pads) are binned."""
        s, n = self.spec, len(poses)
        # q_j = ((p - t) . R[:, j] - lo_j) / cell_j for the gripper axes j = x, y, z
        W = poses[:, :3, :3] * self._inv_cell[None, None, :]  # (n, 3, 3), column j scaled
        off = np.einsum("ni,nij->nj", poses[:, :3, 3] - self._centre, W) + self.lo * self._inv_cell  # (n, 3)
        Q = (W.transpose(2, 0, 1).reshape(3 * n, 3).astype(np.float32) @ self._points32.T).reshape(3, n, -1)
        o = off.astype(np.float32)[:, :, None]  # (n, 3, 1)
        ox, oy, oz = o[:, 0], o[:, 1], o[:, 2]
        near = (Q[1] >= oy) & (Q[1] <= oy + s.ny) & (Q[0] >= ox) & (Q[0] < ox + s.nx) & (Q[2] < oz + s.nz)
        k, i = np.nonzero(near)
        x, y, z = (Q[j, k, i] - o[k, j, 0] for j in range(3))
        # the bounds again on the differences: Q < o + n does not make Q - o < n in float32
        inside = (x >= 0) & (x < s.nx) & (y >= 0) & (y < s.ny) & (z >= 0) & (z < s.nz)
        ix, iy, iz = (np.floor(v[inside]).astype(np.int64) for v in (x, y, z))
        ncell = s.nx * s.ny * s.nz
        flat = k[inside] * ncell + (ix * s.ny + iy) * s.nz + iz
        w = self._weights  # None: every point stands for the same area (a mesh's sample), counts suffice

        def weights(mask: np.ndarray) -> np.ndarray | None:
            return None if w is None else w[i[mask]]

        grid = np.bincount(flat, weights=weights(inside), minlength=n * ncell).reshape(n, ncell)
        if s.normals:  # (n . x_gripper)² of each binned point: x_gripper is column 0 of the pose's rotation
            nx = np.einsum("ki,ki->k", self._normals32[i[inside]], poses[k[inside], :3, 0].astype(np.float32))
            aligned = np.bincount(flat, weights=nx * nx if w is None else nx * nx * w[i[inside]],
                                  minlength=n * ncell).reshape(n, ncell)
            grid = np.concatenate([grid, aligned], axis=1)
        across = (x >= self._across_x[0]) & (x <= self._across_x[1])
        between = across & (z >= self._between_z[0]) & (z <= self._between_z[1])
        hand = across & (z < self._palm_q)
        scale = self.area_per_point / self.cell_face
        share = np.bincount(k[inside], weights=weights(inside), minlength=n) / (
            len(self.points) if w is None else max(self.total_area, 1e-300))
        extra = np.stack([np.bincount(k[between], weights=weights(between), minlength=n) * scale,
                          np.bincount(k[hand], weights=weights(hand), minlength=n) * scale, share], axis=1)
        parts = [grid * scale, extra]
        if s.context:  # gripper-frame coordinate j of a point: (Q_j - o_j) * cell_j + lo_j
            com = np.einsum("ni,nij->nj", self.com - poses[:, :3, 3], poses[:, :3, :3])
            cell, lo = self.cell[None, :], self.lo[None, :]
            lo_q = (Q.min(axis=2).T - o[:, :, 0]) * cell + lo
            hi_q = (Q.max(axis=2).T - o[:, :, 0]) * cell + lo
            down = -poses[:, 2, :3]  # the mesh frame's -z in the gripper frame: R^T (0, 0, -1)
            parts.append(np.concatenate([com, lo_q, hi_q, down], axis=1))
        return np.concatenate(parts, axis=1)
