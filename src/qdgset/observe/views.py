"""N seeded camera views of one object: exact depth, mask, partial point cloud (camera and mesh
frame), normals, optional noise and a fixed-size subsample (docs/observations.md).

Viewpoints: directions uniform on the sphere (or the upper hemisphere of the mesh frame), each
camera looking at the centre of the object's bounding box with a uniform random roll, at a distance
where the object's bounding sphere spans ``fill`` of the image's smaller side (or uniform in a given
range). Everything is drawn from ``(seed, view index)``: a view does not depend on how many are
rendered with it.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field

import numpy as np
import trimesh

from qdgset.errors import ConfigError
from qdgset.observe.camera import Intrinsics, fill_distance, look_at, view_directions
from qdgset.observe.noise import NoiseModel, noise_rng
from qdgset.observe.raycast import Raycaster

SAMPLERS = ("fps", "voxel")


@dataclass(frozen=True)
class ViewSettings:
    """How views are rendered (units: pixels, degrees, metres)."""

    views: int = 8
    width: int = 640
    height: int = 480
    fov: float = 60.0  # horizontal field of view, used unless ``intrinsics`` is given
    intrinsics: tuple[float, float, float, float] | None = None  # fx, fy, cx, cy (pixels)
    distance: tuple[float, float] | None = None  # camera distance range (m); None: from ``fill``
    fill: float = 0.6  # share of the image's smaller side the bounding sphere spans
    hemisphere: bool = False  # upper hemisphere (z >= 0 of the mesh frame) only
    seed: int = 0
    noise: NoiseModel = field(default_factory=NoiseModel)
    points: int = 0  # >0: also store a subsample of this many points per view
    sampler: str = "fps"  # fps (farthest point) or voxel
    voxel: float = 0.002  # voxel size (m) of the voxel sampler

    def __post_init__(self) -> None:
        if int(self.views) < 1:
            raise ConfigError(f"views must be at least 1, got {self.views}")
        if self.sampler not in SAMPLERS:
            raise ConfigError(f"unknown point sampler {self.sampler!r}; known: {', '.join(SAMPLERS)}")
        if int(self.points) < 0:
            raise ConfigError("points must be >= 0")
        if self.distance is not None:
            lo, hi = self.distance
            if not (0 < lo <= hi and math.isfinite(hi)):
                raise ConfigError(f"distance range must be 0 < LO <= HI, got {lo} {hi}")
        if self.voxel <= 0:
            raise ConfigError("voxel size must be positive")
        self.camera()  # checks the image size, field of view or intrinsics

    def camera(self) -> Intrinsics:
        if self.intrinsics is not None:
            fx, fy, cx, cy = (float(x) for x in self.intrinsics)
            return Intrinsics(int(self.width), int(self.height), fx, fy, cx, cy)
        return Intrinsics.from_fov(int(self.width), int(self.height), float(self.fov))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["noise"] = self.noise.to_dict()
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> "ViewSettings":
        """Settings from :meth:`to_dict`'s form or a config table (``noise`` a dict or a
        :meth:`NoiseModel.parse` string, sequences for ``intrinsics`` and ``distance``)."""
        d = dict(d)
        noise = d.pop("noise", None)
        for key in ("intrinsics", "distance"):
            if d.get(key) is not None:
                d[key] = tuple(float(x) for x in d[key])
        return cls(**d, noise=NoiseModel.parse(noise) if isinstance(noise, str) else NoiseModel(**(noise or {})))


@dataclass
class ViewSet:
    """The views of one object. Per view ``v``: ``T_object_camera[v]`` (4,4), ``depth[v]`` (H,W)
    float32 m (0 = no return), and its points ``points[offsets[v]:offsets[v+1]]`` (camera frame,
    float32 m) with their pixels (row, col) and normals (camera frame); ``sample[v]`` the indices of
    the subsample within the view's points (empty without one)."""

    settings: ViewSettings
    intrinsics: Intrinsics
    T_object_camera: np.ndarray
    depth: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    pixels: np.ndarray
    offsets: np.ndarray
    sample: np.ndarray

    def __len__(self) -> int:
        return len(self.T_object_camera)

    def view_points(self, v: int) -> np.ndarray:
        return self.points[self.offsets[v]:self.offsets[v + 1]]


def object_key(mesh: trimesh.Trimesh) -> int:
    """A 32-bit key of a mesh's geometry, so that two objects rendered with one seed differ."""
    h = hashlib.sha256(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return int.from_bytes(h.digest()[:4], "little")


def farthest_points(points: np.ndarray, k: int, *, candidates: int | None = None) -> np.ndarray:
    """Indices of ``k`` farthest-point samples (the first is the point nearest the centroid; fewer
    points than ``k``: all of them, then repeats in order). ``candidates``: run on every j-th point
    only, so that at most that many are considered (a view's points are in raster order, so the
    stride keeps them spread over the image); None: ``8 k``."""
    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    if n <= k:
        return np.resize(np.arange(n), k).astype(np.int64)
    stride = max(1, -(-n // max(k, candidates if candidates is not None else 8 * k)))
    pool = np.arange(0, n, stride)
    p = np.asarray(points, dtype=np.float32)[pool]
    idx = np.empty(k, dtype=np.int64)
    idx[0] = int(np.argmin(np.sum((p - p.mean(axis=0)) ** 2, axis=1)))
    dist = np.sum((p - p[idx[0]]) ** 2, axis=1)
    for i in range(1, k):
        idx[i] = int(np.argmax(dist))
        np.minimum(dist, np.sum((p - p[idx[i]]) ** 2, axis=1), out=dist)
    return pool[idx]


def voxel_points(points: np.ndarray, k: int, voxel: float) -> np.ndarray:
    """Indices of one point per occupied voxel (the one nearest the voxel's centre), then ``k`` of
    them by farthest-point sampling (or repeated when fewer)."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    cell = np.floor(points / voxel)
    centre_d = np.sum((points - (cell + 0.5) * voxel) ** 2, axis=1)
    order = np.lexsort((centre_d, cell[:, 2], cell[:, 1], cell[:, 0]))
    c = cell[order]
    first = np.ones(len(c), dtype=bool)
    first[1:] = np.any(c[1:] != c[:-1], axis=1)
    keep = np.sort(order[first])
    return keep[farthest_points(points[keep], k)]


def render_views(mesh: trimesh.Trimesh, settings: ViewSettings, *, raycaster: Raycaster | None = None) -> ViewSet:
    """Render ``settings.views`` views of ``mesh`` (its mesh frame, m). ConfigError when no view
    sees the object."""
    intr = settings.camera()
    rc = raycaster or Raycaster(mesh)
    center = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    radius = float(np.linalg.norm(mesh.vertices - center, axis=1).max())
    key = object_key(mesh)
    fixed = fill_distance(radius, intr, settings.fill) if settings.distance is None else None
    subsample = farthest_points if settings.sampler == "fps" else (lambda q, k: voxel_points(q, k, settings.voxel))
    poses, depths, pts, nrm, pix, offsets, samples = [], [], [], [], [], [0], []
    for v in range(int(settings.views)):
        rng = np.random.default_rng([int(settings.seed), key, v, 0x71E3])
        direction = view_directions(1, rng, hemisphere=settings.hemisphere)[0]
        dist = fixed if fixed is not None else float(rng.uniform(*settings.distance))
        T = look_at(center + dist * direction, center, roll=float(rng.uniform(0.0, 2 * math.pi)))
        img = rc.render(intr, T)
        z = settings.noise.apply(img.depth, img.rows, img.cols, img.points, img.normals, noise_rng(settings.seed, key, v))
        keep = z > 0
        depth = np.zeros_like(img.depth)
        depth[img.rows[keep], img.cols[keep]] = z[keep]
        p = img.points[keep] * (z[keep] / img.points[keep, 2])[:, None]  # along each pixel's ray
        poses.append(T)
        depths.append(depth)
        pts.append(p.astype(np.float32))
        nrm.append(img.normals[keep].astype(np.float32))
        pix.append(np.stack([img.rows[keep], img.cols[keep]], axis=1).astype(np.int32))
        offsets.append(offsets[-1] + int(keep.sum()))
        if settings.points:
            s = subsample(p, int(settings.points)) if len(p) else np.full(int(settings.points), -1)
            samples.append(np.asarray(s, dtype=np.int64))
    if offsets[-1] == 0:
        raise ConfigError(f"no view sees the object (all {settings.views} depth images are empty): "
                          "check the distance range and the field of view")
    return ViewSet(
        settings=settings, intrinsics=intr, T_object_camera=np.stack(poses), depth=np.stack(depths),
        points=np.concatenate(pts), normals=np.concatenate(nrm), pixels=np.concatenate(pix),
        offsets=np.asarray(offsets, dtype=np.int64),
        sample=np.stack(samples) if samples else np.zeros((len(poses), 0), dtype=np.int64),
    )
