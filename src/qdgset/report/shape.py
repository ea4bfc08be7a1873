"""What is drawn of a grasp: the gripper's or the hand's geometry in the grasp frame ``G`` at that
grasp's configuration, for the report's figures, ``show-grasp`` and the viewer alike.

:func:`grasp_shape` is the one place that knows the kinds. A :class:`Shape` holds

- ``parts``: convex hulls (vertices in ``G``, faces), for solid drawings;
- ``segments``: a line drawing in ``G``, for the viewer and the line figures.

A parallel-jaw gripper (:class:`~qdgset.grippers.spec.GripperSpec`) at an opening gives its hulls
(:func:`~qdgset.report.glyph.hand_meshes`) and ACRONYM's glyph
(:func:`~qdgset.report.glyph.glyph_segments`), as before. A hand
(:class:`~qdgset.grippers.hand.HandSpec`) at a joint vector gives one hull per link (the body's
collision geometry, :attr:`HandSpec.links`) placed by the hand's kinematics, and the edges of those
hulls (simplified to at most :data:`WIRE_VERTICES` vertices per link) as its line drawing. Without
a spec (a hand file whose YAML is not found here) a grasp is drawn as its frame: the approach axis
up to the hand's recorded reach, the closing axis across its span, a short ``y`` tick.

:class:`GraspShapes` resolves a grasp file's gripper once (:func:`file_spec`: ``run/gripper_json``;
a hand's YAML is reloaded from the path recorded there) and gives each row's shape: a hand at the
file's ``grasps/hand/grasp_qpos`` (where the joints came to rest; ``pregrasp_qpos`` where that is
NaN), a parallel-jaw gripper at ``gripper/configuration``.
"""

from __future__ import annotations

import functools
import json
from typing import Any, NamedTuple

import numpy as np

from qdgset.dataset.dexgraspbench import hand_from_file
from qdgset.grippers import panda
from qdgset.grippers.retarget import file_gripper
from qdgset.report.glyph import glyph_segments, hand_meshes, transform_points

#: Vertices kept per link hull in a hand's line drawing (farthest points of the full hull).
WIRE_VERTICES = 20
#: What the report, the viewer and ``show-grasp`` say when a hand cannot be drawn.
FALLBACK = ("its grasps are drawn as grasp frames (the approach axis up to the hand's reach, the closing axis "
            "across its span), not as the hand")


class Part(NamedTuple):
    """One convex piece of a drawn gripper, in ``G``."""

    vertices: np.ndarray  # (V, 3) m
    faces: np.ndarray  # (F, 3) indices
    name: str  # hand, finger_left, finger_right (parallel jaw); palm or a finger's name (hand)
    body: bool  # the hand body or palm (drawn in the grasp's colour; fingers darker)


class Shape(NamedTuple):
    """The drawing of one grasp in its grasp frame ``G`` (m)."""

    parts: tuple[Part, ...]
    segments: np.ndarray  # (S, 2, 3)

    @property
    def points(self) -> np.ndarray:
        """Every drawn point (hull vertices, and the line drawing's ends), (P, 3)."""
        return np.concatenate([p.vertices for p in self.parts] + [self.segments.reshape(-1, 3)])


def is_hand(spec: Any) -> bool:
    """True for a multi-finger :class:`~qdgset.grippers.hand.HandSpec` (it has links and joints)."""
    return hasattr(spec, "link_poses")


def grasp_shape(spec: Any, config: Any) -> Shape:
    """The shape of ``spec`` at ``config`` in ``G``: a GripperSpec (or None: the Panda) at an opening
    (m); a HandSpec at a joint vector (rad, its ``joints`` order); ``FrameGlyph`` for no spec."""
    if isinstance(spec, FrameGlyph):
        return spec.shape()
    if is_hand(spec):
        links = _hand_links(spec)
        T = spec.link_poses(np.asarray(config, float))
        parts, segs = [], []
        for (owner, verts, faces, wire, edges), t in zip(links, T):
            parts.append(Part(verts @ t[:3, :3].T + t[:3, 3], faces, owner, owner == "palm"))
            w = wire @ t[:3, :3].T + t[:3, 3]
            segs.append(w[edges])
        return Shape(tuple(parts), np.concatenate(segs) if segs else np.zeros((0, 2, 3)))
    opening = float(config)
    parts = tuple(Part(np.asarray(v, float), np.asarray(f), name, name == "hand")
                  for v, f, name in hand_meshes(opening, spec))
    return Shape(parts, glyph_segments(opening, spec))


class FrameGlyph(NamedTuple):
    """A grasp drawn as its frame, for a hand that cannot be loaded here (m)."""

    span: float = 0.1
    reach: float = 0.1

    def shape(self) -> Shape:
        h = 0.5 * self.span
        seg = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, self.reach]],  # approach
                        [[-h, 0.0, 0.0], [h, 0.0, 0.0]],  # closing axis, across the span
                        [[0.0, 0.0, 0.0], [0.0, 0.5 * h, 0.0]]])  # +y tick: which side is which
        return Shape((), seg)

    @property
    def tcp_z(self) -> float:
        return 0.5 * self.reach


# --------------------------------------------------------------------------------------------
# A hand's links as drawable hulls (computed once per hand, in each link's own frame)
# --------------------------------------------------------------------------------------------
def _hull(points: np.ndarray):
    from scipy.spatial import ConvexHull, QhullError

    try:
        return ConvexHull(points)
    except (QhullError, ValueError):
        return ConvexHull(points, qhull_options="QJ")  # flat geometry: a joggled hull


def _edges(h) -> np.ndarray:
    """The hull's edges without the diagonals that split a flat face into triangles, (E, 2)."""
    pairs: dict[tuple[int, int], list[int]] = {}
    for f, tri in enumerate(h.simplices):
        for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
            pairs.setdefault((min(a, b), max(a, b)), []).append(f)
    n = h.equations[:, :3]
    keep = [e for e, fs in pairs.items() if len(fs) != 2 or float(n[fs[0]] @ n[fs[1]]) < 1.0 - 1e-6]
    return np.array(sorted(keep), dtype=np.int64).reshape(-1, 2)


def _farthest(points: np.ndarray, k: int) -> np.ndarray:
    idx = [int(np.argmax(np.linalg.norm(points - points.mean(0), axis=1)))]
    d = np.linalg.norm(points - points[idx[0]], axis=1)
    while len(idx) < min(k, len(points)):
        idx.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(points - points[idx[-1]], axis=1))
    return points[idx]


@functools.lru_cache(maxsize=8)
def _hand_links(hand) -> tuple[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray], ...]:
    """Per link: (owner, hull vertices, hull faces, wire vertices, wire edges), in the link's frame."""
    out = []
    for owner, _body, pts in hand.links:
        if len(pts) < 4:
            continue
        h = _hull(pts)
        used = np.unique(h.simplices)
        remap = np.full(len(pts), -1)
        remap[used] = np.arange(used.size)
        verts, faces = pts[used], remap[h.simplices]
        wire = verts if len(verts) <= WIRE_VERTICES else _farthest(verts, WIRE_VERTICES)
        w = _hull(wire)
        out.append((owner, verts, faces, wire, _edges(w)))
    return tuple(out)


# --------------------------------------------------------------------------------------------
# A grasp file's gripper and the shape of each of its grasps
# --------------------------------------------------------------------------------------------
def file_spec(grasps) -> tuple[Any, str | None]:
    """(the gripper or hand a :class:`~qdgset.dataset.graspfile.GraspSet` was made with, None) or,
    for a hand file whose hand cannot be loaded here (its YAML moved, the file came from another
    machine), (a :class:`FrameGlyph` of its recorded span and reach, why, in one line)."""
    if grasps.hand is None:
        return file_gripper(grasps.run), None
    try:
        return hand_from_file(grasps), None
    except Exception as exc:  # noqa: BLE001 - any failure to load the hand is drawn as frames, never a crash
        try:
            rec = json.loads(grasps.run.get("gripper_json") or "{}")
        except ValueError:
            rec = {}
        name = rec.get("name") or grasps.run.get("gripper") or grasps.gripper_type
        glyph = FrameGlyph(*(float(rec[k]) if isinstance(rec.get(k), (int, float)) and rec[k] > 0 else d
                             for k, d in (("span_m", 0.1), ("reach_m", 0.1))))
        why = str(exc).removeprefix(f"{grasps.path}: ") if grasps.path is not None else str(exc)
        return glyph, f"hand {name} not drawn ({why}): {FALLBACK}"


class GraspShapes:
    """The shapes of one file's grasps: ``spec`` (a GripperSpec, a HandSpec, or a :class:`FrameGlyph`)
    and, for a hand, each row's joint vector from the file."""

    def __init__(self, grasps, spec: Any, note: str | None = None) -> None:
        self.grasps = grasps
        self.spec = spec
        self.note = note  # why the grasps are not drawn as the hand (None: they are)
        self._cache: dict[int, Shape] = {}
        self._q: np.ndarray | None = None

    @classmethod
    def of(cls, grasps) -> GraspShapes:
        """For a file, its gripper resolved by :func:`file_spec`."""
        spec, note = file_spec(grasps)
        return cls(grasps, spec, note)

    @property
    def tcp_z(self) -> float:
        """Depth of the grasp's centre along approach (m): the pad centre, or half a hand's reach."""
        return float(self.spec.tcp_z) if self.spec is not None else panda.TCP_Z

    @property
    def hand_drawn(self) -> bool:
        return is_hand(self.spec)

    def joints(self) -> np.ndarray:
        """The hand's joint vector per grasp (N, J), its ``joints`` order: the file's ``grasp_qpos``,
        ``pregrasp_qpos`` where that is NaN, the pre-shape for joints the file does not name."""
        if self._q is None:
            hand, h, n = self.spec, self.grasps.hand, len(self.grasps)
            q = np.tile(np.asarray(hand.preshape, float), (n, 1))
            if h is not None:
                rest = np.where(np.isfinite(h["grasp_qpos"]), h["grasp_qpos"], h["pregrasp_qpos"])
                col = {name: k for k, name in enumerate(h["joint_names"])}
                for j, name in enumerate(hand.joints):
                    if name in col:
                        v = rest[:, col[name]]
                        q[:, j] = np.where(np.isfinite(v), v, q[:, j])
            self._q = q
        return self._q

    def config(self, row: int) -> Any:
        """What :func:`grasp_shape` takes for grasp ``row``."""
        if self.hand_drawn:
            return self.joints()[int(row)]
        if isinstance(self.spec, FrameGlyph):
            return None
        top = self.spec.max_opening if self.spec is not None else panda.MAX_OPENING
        try:
            w = float(self.grasps.gripper_configuration)
        except (TypeError, ValueError):
            return top
        return w if 0.0 < w <= top + 1e-9 else top

    def shape(self, row: int) -> Shape:
        """Grasp ``row`` drawn in ``G``."""
        key = int(row) if self.hand_drawn else -1  # a parallel-jaw gripper: one opening for the file
        if key not in self._cache:
            self._cache[key] = grasp_shape(self.spec, self.config(row))
        return self._cache[key]

    def placed_segments(self, rows, transforms: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(line segments of grasps ``rows`` placed by ``transforms`` (default the file's
        ``T_object_G`` of those rows), (S, 2, 3); segments per grasp, (len(rows),))."""
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        T = self.grasps.transforms[rows] if transforms is None else np.asarray(transforms, float).reshape(-1, 4, 4)
        if not len(rows):
            return np.zeros((0, 2, 3)), np.zeros(0, np.int64)
        if not self.hand_drawn:  # one drawing for every grasp: placed all at once
            seg = self.shape(rows[0]).segments
            return transform_points(T, seg).reshape(-1, 2, 3), np.full(len(rows), len(seg))
        out = [transform_points(T[k:k + 1], self.shape(r).segments)[0] for k, r in enumerate(rows)]
        return np.concatenate(out), np.array([len(s) for s in out])




def outline_2d(points: np.ndarray) -> np.ndarray | None:
    """The closed convex outline (k+1, 2) of 2-D ``points`` (the first vertex repeated), None when
    they span no area (fewer than three, or collinear)."""
    from scipy.spatial import ConvexHull, QhullError  # lazy: SciPy's spatial module only for figures

    try:
        h = ConvexHull(points)
    except (QhullError, ValueError):
        return None
    v = points[h.vertices]
    return np.vstack([v, v[:1]])


__all__ = ["FALLBACK", "FrameGlyph", "GraspShapes", "Part", "Shape", "file_spec", "grasp_shape", "is_hand", "outline_2d"]
