"""Baseline grasp samplers from "A Billion Ways to Grasp" (Eppner et al., ISRR 2019), vectorised.

Each sampler is ``sampler(n, rng) -> (poses (n,4,4), ok (n,) bool)`` over one object and one
gripper (its palm height, finger depth and opening; the Panda by default); they feed
the same evaluator and archive as the QD search (their samples carry no genome). Geometric
rejections (no antipodal partner, a ray that misses) cost no simulated trial; the antipodal
sampler oversamples so that it usually returns ``n`` accepted poses.

- ``uniform``: wrist uniform in the archive cube, rotation uniform on SO(3).
- ``surface-normal``: a fresh uniform surface point, approach along ``-n``, uniform roll, the
  point at gripper depth ``palm_z + d`` with ``d ~ U[0, finger depth]`` (0.046 m for the Panda) (as the contact space with
  ``nu = 0``).
- ``antipodal``: a fresh surface point, the inward ray along ``-n`` to the opposite surface;
  accepted when the normals are within 15° of antiparallel and the width ≤ the opening; uniform rotation
  about the contact axis, midpoint at a uniform gripper depth in :func:`~qdgset.search.geometry.antipodal_depth`.
- ``approach``: Eppner et al.'s approach-based sampling, the strongest of their samplers on most
  objects: a fresh uniform surface point, the approach axis ``-n`` tilted by a direction uniform on
  the cap of half-angle :data:`APPROACH_MAX_TILT` (45°) around it, uniform roll, the point on the
  approach axis at gripper depth ``palm_z + d`` with ``d ~ U[0, finger depth]`` (Panda: palm 0–4.6 cm from the
  surface point), no filtering.
- ``polar``: a direction ``u`` uniform on the sphere; the approach runs along ``-u`` on the ray
  through the centre of mass; the first surface point hit from outside sits at depth
  ``palm_z + d``, ``d ~ U[0, finger depth]``; uniform roll.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from qdgset.errors import ConfigError
from qdgset.grippers.spec import GripperSpec, panda_spec
from qdgset.objects.prepare import PreparedObject
from qdgset.search import geometry as geo
from qdgset.search.geometry import ANTIPODAL_MAX_ANGLE, antipodal_depth, standoff_max

Sampler = Callable[[int, np.random.Generator], tuple[np.ndarray, np.ndarray]]

#: Largest tilt of the approach sampler's axis from the inward normal (rad).
APPROACH_MAX_TILT = np.pi / 4


def _surface(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    pts, face = trimesh.sample.sample_surface(mesh, int(n), seed=int(rng.integers(2**63)))
    return np.asarray(pts, float), geo.normalize(np.asarray(mesh.face_normals, float)[face])


def uniform_sampler(obj: PreparedObject, center: np.ndarray, side: float) -> Sampler:
    """Uniform SE(3) over the cube ``center ± side/2`` (the archive's cube)."""
    center = np.asarray(center, float)

    def sample(n: int, rng: np.random.Generator):
        t = center + (rng.random((n, 3)) - 0.5) * side
        R = geo.uniform_rotations(n, rng)
        return geo.poses_from(R, t), np.ones(n, bool)

    return sample


def surface_normal_sampler(obj: PreparedObject, gripper: GripperSpec | None = None) -> Sampler:
    gs = gripper or panda_spec()
    dmax = standoff_max(gs)

    def sample(n: int, rng: np.random.Generator):
        p, nrm = _surface(obj.mesh, n, rng)
        R = geo.roll_about_z(geo.frame_from_z(-nrm), rng.uniform(0, 2 * np.pi, n))
        d = rng.uniform(0.0, dmax, n)
        return geo.poses_from(R, geo.wrist_for(p, R, gs.palm_z + d)), np.ones(n, bool)

    return sample


def tilted_directions(axis: np.ndarray, max_tilt: float, rng: np.random.Generator) -> np.ndarray:
    """Unit vectors uniform (in solid angle) on the cap of half-angle ``max_tilt`` around each ``axis`` row."""
    axis = geo.normalize(np.asarray(axis, float))
    n = len(axis)
    cos_t = 1.0 - rng.random(n) * (1.0 - np.cos(max_tilt))
    sin_t = np.sqrt(np.clip(1.0 - cos_t**2, 0.0, None))
    phi = rng.uniform(0, 2 * np.pi, n)
    u = geo.perpendicular(axis)
    v = np.cross(axis, u)
    return cos_t[:, None] * axis + sin_t[:, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v)


def approach_sampler(obj: PreparedObject, *, max_tilt: float = APPROACH_MAX_TILT, gripper: GripperSpec | None = None) -> Sampler:
    gs = gripper or panda_spec()
    dmax = standoff_max(gs)

    def sample(n: int, rng: np.random.Generator):
        p, nrm = _surface(obj.mesh, n, rng)
        a = tilted_directions(-nrm, max_tilt, rng)
        R = geo.roll_about_z(geo.frame_from_z(a), rng.uniform(0, 2 * np.pi, n))
        d = rng.uniform(0.0, dmax, n)
        return geo.poses_from(R, geo.wrist_for(p, R, gs.palm_z + d)), np.ones(n, bool)

    return sample


def antipodal_sampler(obj: PreparedObject, *, max_rounds: int = 8, gripper: GripperSpec | None = None) -> Sampler:
    gs = gripper or panda_spec()
    max_width, depth_range = gs.max_opening, antipodal_depth(gs)
    cos_max = np.cos(ANTIPODAL_MAX_ANGLE)
    fn = np.asarray(obj.mesh.face_normals, float)

    def sample(n: int, rng: np.random.Generator):
        got_p1, got_p2 = [], []
        have = 0
        m = max(16, 2 * n)
        for _ in range(max_rounds):
            p1, n1 = _surface(obj.mesh, m, rng)
            hit, p2, face = geo.first_hits(obj.mesh, p1 - 1e-5 * n1, -n1)
            ok = hit.copy()
            ok[hit] = -np.einsum("ij,ij->i", fn[face[hit]], n1[hit]) >= cos_max
            w = np.linalg.norm(np.nan_to_num(p2) - p1, axis=1)
            ok &= (w <= max_width) & (w > 1e-4)
            got_p1.append(p1[ok])
            got_p2.append(p2[ok])
            have += int(ok.sum())
            if have >= n:
                break
            rate = max(have, 1) / (m * len(got_p1))
            m = int(min(50 * n, max(m, 1.5 * (n - have) / rate)))
        p1 = np.concatenate(got_p1)[:n]
        p2 = np.concatenate(got_p2)[:n]
        k = len(p1)
        x = geo.normalize(p2 - p1)
        theta = rng.uniform(0, 2 * np.pi, k)
        depth = rng.uniform(*depth_range, k)
        u0 = geo.perpendicular(x)
        a = np.cos(theta)[:, None] * u0 + np.sin(theta)[:, None] * np.cross(x, u0)
        R = geo.frame_from_zx(a, x)
        poses = np.tile(np.eye(4), (n, 1, 1))
        poses[:k] = geo.poses_from(R, geo.wrist_for(0.5 * (p1 + p2), R, depth))
        ok = np.zeros(n, bool)
        ok[:k] = True
        return poses, ok

    return sample


def polar_sampler(obj: PreparedObject, gripper: GripperSpec | None = None) -> Sampler:
    gs = gripper or panda_spec()
    dmax = standoff_max(gs)
    com = np.asarray(obj.com, float)
    reach = float(np.linalg.norm(obj.extents)) + 0.1

    def sample(n: int, rng: np.random.Generator):
        u = geo.normalize(rng.normal(size=(n, 3)))
        roll = rng.uniform(0, 2 * np.pi, n)
        d = rng.uniform(0.0, dmax, n)
        hit, p, _ = geo.first_hits(obj.mesh, com + reach * u, -u)
        R = geo.roll_about_z(geo.frame_from_z(-u), roll)
        poses = geo.poses_from(R, geo.wrist_for(np.nan_to_num(p), R, gs.palm_z + d))
        poses[~hit] = np.eye(4)
        return poses, hit

    return sample


SAMPLERS = ("uniform", "surface-normal", "approach", "antipodal", "polar")


def draw_hand_configs(hand, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(synergy (n,), spread (n,) rad) of ``n`` samples: a synergy drawn uniformly and, for a hand
    with a spread joint, a spread uniform over its range (NaN without one)."""
    syn = rng.integers(len(hand.synergies), size=n)
    if hand.spread is None:
        return syn, np.full(n, np.nan)
    lo, hi = hand.ranges[hand.joints.index(hand.spread)]
    return syn, rng.uniform(lo, hi, n)


def with_hand_configs(sampler: Sampler, hand, engine) -> Sampler:
    """``sampler`` for a hand: each sample also gets its configuration (:func:`draw_hand_configs`),
    handed to ``engine.assign`` with its pose."""

    def sample(n: int, rng: np.random.Generator):
        poses, ok = sampler(n, rng)
        syn, sp = draw_hand_configs(hand, len(poses), rng)
        if ok.any():
            engine.assign(poses[ok], syn[ok], sp[ok])
        return poses, ok

    return sample


def make_sampler(name: str, obj: PreparedObject, *, center: np.ndarray, side: float,
                 gripper: GripperSpec | None = None, engine=None) -> Sampler:
    """The sampler ``name`` on ``obj`` for ``gripper`` (default the Panda: standoffs, depths and
    widths from its geometry). A gripper with ``hand_genes`` (a hand) draws each sample's
    configuration too (:func:`with_hand_configs`) and hands it to ``engine``."""
    base = _make_sampler(name, obj, center=center, side=side, gripper=gripper)
    if getattr(gripper, "hand_genes", ()):
        if engine is None:
            raise ConfigError(f"the {name} sampler for hand {gripper.name} needs its trial engine (the synergy goes to it)")
        return with_hand_configs(base, gripper, engine)
    return base


def _make_sampler(name: str, obj: PreparedObject, *, center: np.ndarray, side: float,
                  gripper: GripperSpec | None = None) -> Sampler:
    if name == "uniform":
        return uniform_sampler(obj, center, side)
    if name == "surface-normal":
        return surface_normal_sampler(obj, gripper)
    if name == "approach":
        return approach_sampler(obj, gripper=gripper)
    if name == "antipodal":
        return antipodal_sampler(obj, gripper=gripper)
    if name == "polar":
        return polar_sampler(obj, gripper)

    raise ConfigError(f"unknown sampler {name!r}; known: {', '.join(SAMPLERS)}")
