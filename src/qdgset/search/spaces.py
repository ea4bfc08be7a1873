"""Genome spaces of QDG-6DoF (docs/method.md): genomes in [-1, 1]^G → gripper poses ``T_object_gripper``.

Every space is vectorised: :meth:`GenomeSpace.to_poses` maps an (n, G) batch to (n, 4, 4) poses
and an (n,) mask of genomes that give a pose at all (the antipodal space rejects points without an
antipodal partner; rejected genomes are never simulated). Each gene maps linearly to its range.

- ``contact`` (7 genes ``x y z nu d xi omega``): ``x y z`` pick a point in the object's bounding
  box, snapped to the nearest of ~10^4 surface samples ``p`` (outward normal ``n``). The approach
  axis (gripper ``+z``) is ``-n`` tilted by ``nu ∈ [0, π]`` towards the azimuth ``xi ∈ [0, 2π]``
  (a rotation about the normal) and always passes through ``p``; the hand is placed so that ``p``
  sits at gripper depth ``z = PALM_Z + d`` with ``d ∈ [0, 0.046]`` m, i.e. between the palm
  (``d = 0``) and the fingertips (``d = 0.046``): the pads straddle the contact point for
  ``d ≳ 0.029`` and the fingers wrap deeper for smaller ``d``. ``omega ∈ [0, 2π]`` rolls the hand
  about the approach axis.
- ``approach``: the same with ``nu ∈ [0, π/4]``.
- ``antipodal`` (5 genes ``x y z theta depth``): the snapped point and the point where the inward
  ray along ``-n`` leaves the object; accepted when the normals are within 15° of antiparallel and
  the width is ≤ 0.08 m. The fingers close along the line through both points, the hand is turned
  by ``theta ∈ [0, 2π]`` about it, and the midpoint sits at gripper depth
  ``depth`` in the gripper's :func:`~qdgset.search.geometry.antipodal_depth` range (from just above
  the palm to the fingertips).
- ``raw`` (6 genes ``x y z a b c``): the wrist in a ball around the object's centre (radius: half
  the bounding-box diagonal plus the fingertip length; the cube of genes is mapped radially onto
  the ball) and ZYX Euler angles ``a, c ∈ [-π, π]``, ``b ∈ [-π/2, π/2]``.
"""

from __future__ import annotations

import numpy as np

from qdgset.errors import ConfigError
from qdgset.grippers.spec import GripperSpec, panda_spec
from qdgset.objects.prepare import PreparedObject
from qdgset.search import geometry as geo
from qdgset.search.geometry import SurfaceSamples, antipodal_depth, standoff_max

def _scale(g: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return lo + 0.5 * (np.clip(g, -1.0, 1.0) + 1.0) * (hi - lo)


def _unscale(v: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return np.clip(2.0 * (v - lo) / (hi - lo) - 1.0, -1.0, 1.0)


class GenomeSpace:
    """Base class: ``dim`` genes named ``genes``; map batches of genomes to poses."""

    name = "space"
    genes: tuple[str, ...] = ()

    def __init__(self, obj: PreparedObject, samples: SurfaceSamples | None = None,
                 gripper: GripperSpec | None = None) -> None:
        self.obj = obj
        self._samples = samples
        self.gripper = gripper or panda_spec()
        self.standoff_max = standoff_max(self.gripper)

    @property
    def dim(self) -> int:
        return len(self.genes)

    @property
    def samples(self) -> SurfaceSamples:
        if self._samples is None:
            self._samples = SurfaceSamples.of(self.obj.mesh)
        return self._samples

    def random(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` genomes uniform in [-1, 1]^G."""
        return rng.uniform(-1.0, 1.0, size=(int(n), self.dim))

    def check(self, genomes: np.ndarray) -> np.ndarray:
        g = np.asarray(genomes, dtype=float)
        if g.ndim == 1:
            g = g[None]
        if g.ndim != 2 or g.shape[1] != self.dim:
            raise ConfigError(f"{self.name} genomes must have shape (n, {self.dim}), got {g.shape}")
        return np.clip(g, -1.0, 1.0)

    def to_poses(self, genomes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(poses (n,4,4), ok (n,) bool); poses where ``ok`` is False are identity placeholders."""
        raise NotImplementedError

    def from_poses(self, poses: np.ndarray) -> np.ndarray:
        """Best-effort genomes (n, G) that give (about) ``poses``; NaN rows where none is found.

        Used to seed a search with poses found elsewhere (grasp transfer); ``to_poses`` of the
        result is close to, not always equal to, the given poses.
        """
        return np.full((len(poses), self.dim), np.nan)

    def _box_point(self, g: np.ndarray) -> np.ndarray:
        lo, hi = np.asarray(self.obj.mesh.bounds, dtype=float)
        return lo + 0.5 * (g + 1.0) * (hi - lo)

    def _box_genes(self, p: np.ndarray) -> np.ndarray:
        lo, hi = np.asarray(self.obj.mesh.bounds, dtype=float)
        return np.clip(2.0 * (p - lo) / np.maximum(hi - lo, 1e-12) - 1.0, -1.0, 1.0)


class ContactSpace(GenomeSpace):
    name = "contact"
    genes = ("x", "y", "z", "nu", "d", "xi", "omega")
    nu_max = np.pi
    #: nu = nu_max · t ** nu_power for the gene's position t ∈ [0, 1] (1: linear)
    nu_power = 1.0

    def _nu(self, g: np.ndarray) -> np.ndarray:
        if self.nu_power == 1.0:  # the linear map, computed as it always was (same bits)
            return _scale(g, 0.0, self.nu_max)
        t = 0.5 * (np.clip(g, -1.0, 1.0) + 1.0)
        return self.nu_max * t**self.nu_power

    def _nu_gene(self, nu: np.ndarray) -> np.ndarray:
        if self.nu_power == 1.0:
            return _unscale(nu, 0.0, self.nu_max)
        t = np.clip(nu / self.nu_max, 0.0, 1.0) ** (1.0 / self.nu_power)
        return 2.0 * t - 1.0

    def _normal_frames(self, n: np.ndarray) -> np.ndarray:
        """Frames F = [v, u, -n] (columns): ``z`` along the inward normal."""
        u = geo.perpendicular(n)
        v = np.cross(n, u)
        return np.stack([v, u, -n], axis=2)

    def to_poses(self, genomes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g = self.check(genomes)
        s = self.samples
        idx = s.snap(self._box_point(g[:, :3]))
        p, n = s.points[idx], s.normals[idx]
        nu = self._nu(g[:, 3])
        d = _scale(g[:, 4], 0.0, self.standoff_max)
        xi = _scale(g[:, 5], 0.0, 2 * np.pi)
        omega = _scale(g[:, 6], 0.0, 2 * np.pi)
        R = self._normal_frames(n) @ geo.rot_z(xi) @ geo.rot_y(nu) @ geo.rot_z(omega)
        wrist = geo.wrist_for(p, R, self.gripper.palm_z + d)
        return geo.poses_from(R, wrist), np.ones(len(g), dtype=bool)

    def from_poses(self, poses: np.ndarray) -> np.ndarray:
        poses = np.asarray(poses, dtype=float)
        out = np.full((len(poses), self.dim), np.nan)
        if len(poses) == 0:
            return out
        R, w = poses[:, :3, :3], poses[:, :3, 3]
        a = R[:, :, 2]
        hit, p, _ = geo.first_hits(self.obj.mesh, w, a)
        if not hit.any():
            return out
        s = self.samples
        idx = s.snap(p[hit])
        ps, ns = s.points[idx], s.normals[idx]
        Rh = R[hit]
        F = self._normal_frames(ns)
        L = np.transpose(F, (0, 2, 1)) @ Rh  # = Rz(xi) Ry(nu) Rz(omega)
        al = L[:, :, 2]
        nu = np.arccos(np.clip(al[:, 2], -1.0, 1.0))
        xi = np.mod(np.arctan2(al[:, 1], al[:, 0]), 2 * np.pi)
        M = np.transpose(geo.rot_z(xi) @ geo.rot_y(nu), (0, 2, 1)) @ L
        omega = np.mod(np.arctan2(M[:, 1, 0], M[:, 0, 0]), 2 * np.pi)
        d = np.einsum("ij,ij->i", ps - w[hit], Rh[:, :, 2]) - self.gripper.palm_z
        out[hit] = np.column_stack(
            [
                self._box_genes(ps),
                self._nu_gene(nu),
                _unscale(d, 0.0, self.standoff_max),
                _unscale(xi, 0.0, 2 * np.pi),
                _unscale(omega, 0.0, 2 * np.pi),
            ]
        )
        return out


class ApproachSpace(ContactSpace):
    name = "approach"
    nu_max = np.pi / 4


class NormalSpace(ContactSpace):
    name = "normal"
    nu_max = np.pi / 4
    nu_power = 2.0


class AntipodalSpace(GenomeSpace):
    name = "antipodal"
    genes = ("x", "y", "z", "theta", "depth")

    def to_poses(self, genomes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g = self.check(genomes)
        s = self.samples
        idx = s.snap(self._box_point(g[:, :3]))
        ok_all, p2_all, _, _ = s.antipodal(self.gripper.max_opening)
        ok = ok_all[idx]
        p1 = s.points[idx]
        p2 = np.where(ok[:, None], p2_all[idx], p1 - 0.01 * s.normals[idx])
        x = geo.normalize(p2 - p1)
        theta = _scale(g[:, 3], 0.0, 2 * np.pi)
        depth = _scale(g[:, 4], *antipodal_depth(self.gripper))
        u0 = geo.perpendicular(x)
        a = np.cos(theta)[:, None] * u0 + np.sin(theta)[:, None] * np.cross(x, u0)
        R = geo.frame_from_zx(a, x)
        wrist = geo.wrist_for(0.5 * (p1 + p2), R, depth)
        poses = geo.poses_from(R, wrist)
        poses[~ok] = np.eye(4)
        return poses, ok


class RawSpace(GenomeSpace):
    name = "raw"
    genes = ("x", "y", "z", "a", "b", "c")

    @property
    def radius(self) -> float:
        return 0.5 * float(np.linalg.norm(self.obj.extents)) + self.gripper.fingertip_z

    def to_poses(self, genomes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g = self.check(genomes)
        c = g[:, :3]
        inf = np.abs(c).max(axis=1)
        l2 = np.linalg.norm(c, axis=1)
        ball = c * np.where(l2 > 0, inf / np.where(l2 > 0, l2, 1.0), 0.0)[:, None]
        wrist = self.obj.center + self.radius * ball
        a = _scale(g[:, 3], -np.pi, np.pi)
        b = _scale(g[:, 4], -np.pi / 2, np.pi / 2)
        cc = _scale(g[:, 5], -np.pi, np.pi)
        R = geo.rot_z(a) @ geo.rot_y(b) @ geo.rot_x(cc)
        return geo.poses_from(R, wrist), np.ones(len(g), dtype=bool)

    def from_poses(self, poses: np.ndarray) -> np.ndarray:
        poses = np.asarray(poses, dtype=float)
        R = poses[:, :3, :3]
        ball = (poses[:, :3, 3] - self.obj.center) / self.radius
        l2 = np.linalg.norm(ball, axis=1)
        inf = np.abs(ball).max(axis=1)
        cube = ball * np.where(inf > 0, l2 / np.where(inf > 0, inf, 1.0), 0.0)[:, None]
        b = np.arcsin(np.clip(-R[:, 2, 0], -1.0, 1.0))
        a = np.arctan2(R[:, 1, 0], R[:, 0, 0])
        c = np.arctan2(R[:, 2, 1], R[:, 2, 2])
        out = np.column_stack([cube, _unscale(a, -np.pi, np.pi), _unscale(b, -np.pi / 2, np.pi / 2), _unscale(c, -np.pi, np.pi)])
        out[np.any(np.abs(cube) > 1.0 + 1e-9, axis=1)] = np.nan
        return out


def synergy_of_gene(g: np.ndarray, k: int) -> np.ndarray:
    """The synergy index (0 .. k-1) of a categorical gene in [-1, 1]: ``floor(u·k)`` of its position
    ``u ∈ [0, 1]``, clipped to k-1, so each synergy gets an equal share of the gene (rounding would
    give the two end ones half shares)."""
    u = 0.5 * (np.clip(np.asarray(g, float), -1.0, 1.0) + 1.0)
    return np.minimum(np.floor(u * k), k - 1).astype(np.int64)


def gene_of_synergy(s: np.ndarray, k: int) -> np.ndarray:
    """The centre of synergy ``s``'s share of the gene (the inverse of :func:`synergy_of_gene`)."""
    return 2.0 * (np.asarray(s, float) + 0.5) / k - 1.0


class HandGenes(GenomeSpace):
    """A pose space's genes plus a hand's configuration genes (docs/method.md, "Hands in the search"):
    ``synergy`` (categorical, equal shares, :func:`synergy_of_gene`) and, for a hand with a spread
    joint, ``spread`` (linear over the joint's range, rad). Decoding gives the poses of the pose
    genes and hands each pose's configuration to the engine (``engine.assign``), where it travels
    with the pose through the loop, the archive, the final re-trials and the file."""

    def __init__(self, base: GenomeSpace, engine) -> None:
        super().__init__(base.obj, base._samples, base.gripper)
        self.base = base
        self.engine = engine
        self.name = base.name
        self.genes = tuple(base.genes) + tuple(base.gripper.hand_genes)
        hand = base.gripper
        self._k = len(hand.synergies)
        self._spread = None if hand.spread is None else tuple(hand.ranges[hand.joints.index(hand.spread)])

    @property
    def samples(self) -> SurfaceSamples:
        return self.base.samples

    def configs(self, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(synergy (n,), spread (n,) rad, NaN without a spread joint) of genomes (n, G)."""
        d = self.base.dim
        syn = synergy_of_gene(g[:, d], self._k)
        spread = np.full(len(g), np.nan) if self._spread is None else _scale(g[:, d + 1], *self._spread)
        return syn, spread

    def to_poses(self, genomes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g = self.check(genomes)
        poses, ok = self.base.to_poses(g[:, : self.base.dim])
        syn, spread = self.configs(g)
        if ok.any():
            self.engine.assign(poses[ok], syn[ok], spread[ok])
        return poses, ok

    def from_poses(self, poses: np.ndarray) -> np.ndarray:
        """The pose genes of the base space and the configuration genes of poses the engine knows
        (NaN rows for poses it was never given a configuration)."""
        poses = np.asarray(poses, dtype=float)
        out = np.full((len(poses), self.dim), np.nan)
        d = self.base.dim
        out[:, :d] = self.base.from_poses(poses)
        syn, spread = self.engine.configuration(poses, strict=False)
        out[:, d] = gene_of_synergy(syn, self._k)
        if self._spread is not None:
            out[:, d + 1] = np.where(np.isnan(spread), np.nan, _unscale(spread, *self._spread))
        out[syn < 0] = np.nan
        return out


SPACES: dict[str, type[GenomeSpace]] = {
    "contact": ContactSpace,
    "approach": ApproachSpace,
    "normal": NormalSpace,
    "antipodal": AntipodalSpace,
    "raw": RawSpace,
}


def make_space(name: str, obj: PreparedObject, samples: SurfaceSamples | None = None,
               gripper: GripperSpec | None = None, engine=None) -> GenomeSpace:
    """The genome space ``name`` (contact, approach, antipodal, raw) on ``obj`` for ``gripper``
    (default the Panda; a :class:`~qdgset.grippers.hand.HandSpec` too): standoffs, depths and
    widths come from the gripper's geometry. A gripper with ``hand_genes`` (a hand) gets them after
    the pose genes (:class:`HandGenes`); ``engine`` (its trial engine) then receives each decoded
    pose's configuration."""
    if name not in SPACES:
        raise ConfigError(f"unknown genome space {name!r}; known: {', '.join(SPACES)}")
    space = SPACES[name](obj, samples, gripper)
    if getattr(space.gripper, "hand_genes", ()):
        if engine is None:
            raise ConfigError(f"the {name} space for hand {space.gripper.name} needs its trial engine (the synergy goes to it)")
        return HandGenes(space, engine)
    return space
