"""Geometry the search needs: surface samples of an object, batched frames and rotations, ray casts.

Plain functions over numpy arrays (trimesh style); everything is vectorised over a batch, nothing
loops over triangles in Python. Frames follow docs/conventions.md: a gripper rotation's columns are the
gripper ``x`` (closing), ``y`` and ``z`` (approach) axes in the object frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from qdgset.grippers import panda

#: Surface samples per object used by the genome spaces (docs/method.md: ~10^4).
DEFAULT_SURFACE_SAMPLES = 10_000
#: Fixed sampling seed: the same mesh always gives the same samples.
SURFACE_SEED = 0
#: Antipodal acceptance (docs/method.md): normals within this angle of antiparallel (rad) ...
ANTIPODAL_MAX_ANGLE = np.deg2rad(15.0)
#: ... and a width the open hand can take (m; the Panda's, other grippers use their ``max_opening``).
ANTIPODAL_MAX_WIDTH = panda.MAX_OPENING
def standoff_max(gripper) -> float:
    """The standoff range (m) of the contact and approach spaces for ``gripper`` (a
    :class:`~qdgset.grippers.spec.GripperSpec`): the contact point lies between the palm (``d = 0``:
    at ``z = palm_z`` in the gripper frame) and the fingertips (``fingertip_z - palm_z``, 0.046 m
    for the Panda), i.e. somewhere along the fingers."""
    return gripper.fingertip_z - gripper.palm_z


def antipodal_depth(gripper) -> tuple[float, float]:
    """Gripper depth range (m, gripper ``z``) of an antipodal midpoint: 1 cm above the palm to 4 mm
    short of the fingertips."""
    return (gripper.palm_z + 0.010, gripper.fingertip_z - 0.004)


def normalize(v: np.ndarray, axis: int = -1) -> np.ndarray:
    n = np.linalg.norm(v, axis=axis, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def perpendicular(v: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each unit vector of ``v`` (n,3), continuous away from ±x."""
    helper = np.zeros_like(v)
    use_x = np.abs(v[:, 2]) > 0.9
    helper[use_x, 0] = 1.0
    helper[~use_x, 2] = 1.0
    return normalize(np.cross(helper, v))


def _elementary(a: np.ndarray, i: int, j: int) -> np.ndarray:
    """(n,3,3) rotations by angles ``a`` (rad) in the (i, j) plane, written out from cos and sin.

    Not ``Rotation.from_euler``: SciPy goes through quaternions and differs in the last bit, and a
    search is chaotic enough for such a bit to change which grasps it finds; these keep every
    method's output for a seed what it was.
    """
    a = np.asarray(a, float).reshape(-1)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((len(a), 3, 3))
    k = 3 - i - j
    R[:, i, i], R[:, i, j], R[:, j, i], R[:, j, j], R[:, k, k] = c, -s, s, c, 1.0
    return R


def rot_z(a: np.ndarray) -> np.ndarray:
    """(n,3,3) rotations by angles ``a`` (rad) about z."""
    return _elementary(a, 0, 1)


def rot_y(a: np.ndarray) -> np.ndarray:
    """(n,3,3) rotations by angles ``a`` (rad) about y."""
    return _elementary(a, 2, 0)


def rot_x(a: np.ndarray) -> np.ndarray:
    """(n,3,3) rotations by angles ``a`` (rad) about x."""
    return _elementary(a, 1, 2)


def frame_from_z(z: np.ndarray) -> np.ndarray:
    """Right-handed rotations (n,3,3) whose third column is the unit vector ``z`` (n,3)."""
    x = perpendicular(z)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2)


def frame_from_zx(z: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Rotations with third column ``z`` and first column ``x`` (orthogonalised against ``z``)."""
    z = normalize(z)
    x = normalize(x - np.sum(x * z, axis=1, keepdims=True) * z)
    return np.stack([x, np.cross(z, x), z], axis=2)


def roll_about_z(R: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Rotate each frame about its own ``z`` (approach) axis by ``roll``."""
    return R @ rot_z(roll)


def poses_from(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(n,4,4) homogeneous transforms from rotations (n,3,3) and translations (n,3)."""
    T = np.zeros((len(R), 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = t
    T[:, 3, 3] = 1.0
    return T


def wrist_for(point: np.ndarray, R: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Wrist (hand base) position that puts ``point`` at gripper-frame ``z = depth`` on the approach axis."""
    return point - depth[:, None] * R[:, :, 2]


def uniform_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n,3,3) rotations uniform on SO(3), drawn from ``rng`` (SciPy's ``Rotation.random``)."""
    return Rotation.random(int(n), random_state=rng).as_matrix().reshape(-1, 3, 3)


def first_hits(mesh: trimesh.Trimesh, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First intersection of each ray with ``mesh``: (hit (n,) bool, point (n,3), face (n,) int, -1 = miss).

    Batched through trimesh's ray intersector (one call for all rays); the nearest hit along each
    ray is kept.
    """
    n = len(origins)
    hit = np.zeros(n, dtype=bool)
    pts = np.full((n, 3), np.nan)
    faces = np.full(n, -1, dtype=np.int64)
    if n == 0:
        return hit, pts, faces
    loc, ray_idx, tri_idx = mesh.ray.intersects_location(origins, directions, multiple_hits=True)
    if len(ray_idx) == 0:
        return hit, pts, faces
    dist = np.einsum("ij,ij->i", loc - origins[ray_idx], directions[ray_idx])
    order = np.lexsort((dist, ray_idx))
    ray_s = ray_idx[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = ray_s[1:] != ray_s[:-1]
    sel = order[first]
    hit[ray_idx[sel]] = True
    pts[ray_idx[sel]] = loc[sel]
    faces[ray_idx[sel]] = tri_idx[sel]
    return hit, pts, faces


@dataclass
class SurfaceSamples:
    """~10^4 points on an object's surface with outward normals, and a k-d tree to snap points to them.

    ``partner*`` (filled by :meth:`antipodal`): for each sample, the surface point where the inward
    ray along ``-normal`` leaves the object, its normal, the width, and whether the pair is
    antipodal (normals within :data:`ANTIPODAL_MAX_ANGLE` of antiparallel, width ≤ 0.08 m).
    """

    points: np.ndarray
    normals: np.ndarray
    mesh: trimesh.Trimesh
    tree: cKDTree = field(repr=False)
    _antipodal: dict = field(default_factory=dict, repr=False)

    @classmethod
    def of(cls, mesh: trimesh.Trimesh, count: int = DEFAULT_SURFACE_SAMPLES, seed: int = SURFACE_SEED) -> "SurfaceSamples":
        pts, face = trimesh.sample.sample_surface(mesh, int(count), seed=seed)
        nrm = np.asarray(mesh.face_normals)[face]
        pts = np.asarray(pts, dtype=float)
        return cls(points=pts, normals=normalize(np.asarray(nrm, dtype=float)), mesh=mesh, tree=cKDTree(pts))

    def snap(self, query: np.ndarray) -> np.ndarray:
        """Index of the nearest sample to each query point (n,3)."""
        _, idx = self.tree.query(np.asarray(query, dtype=float))
        return np.asarray(idx, dtype=np.int64)

    def antipodal(self, max_width: float = ANTIPODAL_MAX_WIDTH) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(ok (n,), partner points (n,3), partner normals (n,3), widths (n,)) for all samples, pairs
        at most ``max_width`` (m, the gripper's opening) apart (cached per width)."""
        key = float(max_width)
        if key not in self._antipodal:
            self._antipodal[key] = antipodal_partners(self.mesh, self.points, self.normals, max_width=key)
        return self._antipodal[key]


def antipodal_partners(mesh: trimesh.Trimesh, points: np.ndarray, normals: np.ndarray, *,
                       max_width: float = ANTIPODAL_MAX_WIDTH) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cast a ray from each point along ``-normal`` through the object; test the pair (docs/method.md)
    with ``max_width`` (m) the widest the open hand takes."""
    eps = 1e-5
    d = -normals
    hit, p2, face = first_hits(mesh, points + eps * d, d)
    n2 = np.full_like(points, np.nan)
    n2[hit] = np.asarray(mesh.face_normals)[face[hit]]
    width = np.linalg.norm(p2 - points, axis=1)
    cosang = -np.einsum("ij,ij->i", np.nan_to_num(n2), normals)
    ok = hit & (cosang >= np.cos(ANTIPODAL_MAX_ANGLE)) & (width <= max_width) & (width > 1e-4)
    return ok, p2, n2, np.where(hit, width, np.inf)
