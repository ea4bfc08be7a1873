"""A vectorised, conservative pre-screen for the penetration query of the open hand.

MuJoCo's exact query (``mj_collision`` per pose) costs tens of microseconds on a decomposed scan.
Most poses a search proposes are either far from the object or deep inside it; both can be decided
for a whole batch with numpy, and only the rest goes to MuJoCo:

- **certainly free**: the bounding sphere of the hand and of the volume its fingers sweep while
  closing misses the object's bounding sphere (so the pose is valid and closes on air);
- **certainly penetrating**: a probe point lying at least ``probe_depth`` inside one of the hand's
  convex hulls also lies, according to a depth grid of the object's convex parts, at least
  ``probe_depth`` inside one part. Those two convex shapes then share a ball of that radius, so their
  penetration depth (what MuJoCo reports for the pair: the shortest translation that separates
  them, which must separate the ball's two copies) is at least ``2·probe_depth``; the evaluator
  uses ``probe_depth = max(1 mm, 2 × tolerance)``, four times the tolerance or more. The grid
  stores, at each cell centre, the depth inside the deepest part (the max of its face-plane
  distances, exact inside a convex polytope); a point at distance ≤ ``h·√3/2`` from the centre
  differs by at most that much (1-Lipschitz), which the test subtracts. A part with many vertices (a finely tessellated round
  scan) is bounded by the hull of 128 of its vertices, which lies inside it: the depths are
  then smaller, never larger, and the grid builds in a fraction of a second.

Everything undecided is answered by MuJoCo, so labels are exactly those of the exact query.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from qdgset.grippers.spec import GripperSpec, panda_spec


def _halfspaces(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    hull = trimesh.convex.convex_hull(vertices)
    normals = np.asarray(hull.face_normals)
    offsets = np.einsum("ij,ij->i", normals, np.asarray(hull.vertices)[hull.faces[:, 0]])
    return normals, offsets


def _inner_vertices(vertices: np.ndarray, k: int = 128) -> np.ndarray:
    """At most ``k`` of ``vertices``, spread out (farthest-point order from the first). Their hull
    lies inside the hull of all of them, so its depth function is a safe bound for the screen, with
    far fewer faces on a finely tessellated round part."""
    v = np.unique(np.asarray(vertices, dtype=float), axis=0)
    if len(v) <= k:
        return v
    pick = [0]
    d = np.linalg.norm(v - v[0], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(d))
        pick.append(i)
        d = np.minimum(d, np.linalg.norm(v - v[i], axis=1))
    return v[pick]


def _inner_points(vertices: np.ndarray, spacing: float, depth: float) -> np.ndarray:
    """Grid points at least ``depth`` inside the convex hull of ``vertices``."""
    A, b = _halfspaces(vertices)
    lo, hi = vertices.min(0), vertices.max(0)
    axes = [np.arange(lo[i] + depth, hi[i] - depth + 1e-12, spacing) for i in range(3)]
    if any(len(a) == 0 for a in axes):
        return np.zeros((0, 3))
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    inside = (pts @ A.T - b).max(axis=1) <= -depth
    return pts[inside]


@dataclass
class PenetrationScreen:
    """Pre-screen for one object (object frame) and the open Panda hand (gripper frame)."""

    origin: np.ndarray
    cell: float
    depth_grid: np.ndarray  # signed depth at cell centres: negative inside a part (m, float32)
    probes: np.ndarray  # (M,3) points deep inside the open hand, gripper frame
    probe_depth: float
    hand_center: np.ndarray
    hand_radius: float
    obj_center: np.ndarray
    obj_radius: float
    reach: float = 1e-3  # the protocol's contact distance: nearer than this counts as touching
    group: int = 32  # probes tested together (see screen)

    def __post_init__(self) -> None:
        order = np.argsort(-self.probes[:, 2], kind="stable") if len(self.probes) else np.zeros(0, int)
        p = self.probes[order].astype(np.float32)
        self._probe_groups = [p[a : a + self.group] for a in range(0, len(p), self.group)]

    @classmethod
    def build(cls, parts: list[np.ndarray], *, probe_depth: float = 0.001, cells: int = 96,
              reach: float = 1e-3, gripper: GripperSpec | None = None, hand_spacing: float = 0.016,
              finger_spacing: float = 0.006) -> "PenetrationScreen":
        """Screen for an object's convex parts and ``gripper`` (default the Panda); ``reach`` (m) is
        the protocol's contact distance; probes lie on grids of ``hand_spacing`` (palm) and
        ``finger_spacing`` (fingers, knuckles at 4 mm), in metres."""
        allv = np.concatenate(parts)
        lo, hi = allv.min(0), allv.max(0)
        cell = float((hi - lo).max() / cells)
        shape = np.maximum(np.ceil((hi - lo) / cell).astype(int), 1)
        origin = lo
        centres = [origin[i] + (np.arange(shape[i]) + 0.5) * cell for i in range(3)]
        grid = np.full(tuple(shape), np.inf)
        for part in parts:
            A, b = _halfspaces(_inner_vertices(part))
            plo, phi = part.min(0), part.max(0)
            sl = []
            for i in range(3):
                i0 = int(np.clip(np.floor((plo[i] - origin[i]) / cell), 0, shape[i] - 1))
                i1 = int(np.clip(np.ceil((phi[i] - origin[i]) / cell), 0, shape[i] - 1)) + 1
                sl.append(slice(i0, i1))
            sub = np.stack(np.meshgrid(centres[0][sl[0]], centres[1][sl[1]], centres[2][sl[2]], indexing="ij"), -1)
            flat = sub.reshape(-1, 3)
            d = np.empty(len(flat))
            for a in range(0, len(flat), 20000):
                d[a : a + 20000] = (flat[a : a + 20000] @ A.T - b).max(axis=1)
            region = grid[sl[0], sl[1], sl[2]]
            grid[sl[0], sl[1], sl[2]] = np.minimum(region, d.reshape(region.shape))
        gs = gripper or panda_spec()
        g = gs.geometry
        if gs.linkage:
            open_left, open_right = gs.fingers_at(gs.max_finger)
            shut_left, shut_right = gs.fingers_at(0.0)
            knuckles_open = gs.knuckles_at(gs.max_finger)
            knuckles = knuckles_open + gs.knuckles_at(0.0) + [v for q in np.linspace(0, gs.max_finger, 9) for v in gs.fingers_at(q)]
        else:
            open_left = g.finger_left + [gs.max_finger, 0.0, gs.finger_joint_z]
            open_right = g.finger_right + [-gs.max_finger, 0.0, gs.finger_joint_z]
            closed = np.array([0.0, 0.0, gs.finger_joint_z])
            shut_left, shut_right = g.finger_left + closed, g.finger_right + closed
            knuckles_open, knuckles = [], []
        probes = np.concatenate([
            _inner_points(g.hand, hand_spacing, probe_depth),
            _inner_points(open_left, finger_spacing, probe_depth),
            _inner_points(open_right, finger_spacing, probe_depth),
            *[_inner_points(k, 0.004, probe_depth) for k in knuckles_open],
        ])
        hand_all = np.concatenate([g.hand, open_left, open_right, shut_left, shut_right, *knuckles])
        hc = 0.5 * (hand_all.min(0) + hand_all.max(0))
        oc = 0.5 * (lo + hi)
        return cls(
            origin=origin,
            cell=cell,
            depth_grid=grid.astype(np.float32),  # float32 rounding (< 1 nm here) is inside the 1 µm slack
            probes=probes,
            probe_depth=probe_depth,
            hand_center=hc,
            hand_radius=float(np.linalg.norm(hand_all - hc, axis=1).max()),
            obj_center=oc,
            obj_radius=float(np.linalg.norm(allv - oc, axis=1).max()),
            reach=float(reach),
        )

    def screen(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(certainly_free, certainly_penetrating) boolean arrays for ``T_object_gripper`` poses."""
        R = poses[:, :3, :3]
        t = poses[:, :3, 3]
        hc = np.einsum("nij,j->ni", R, self.hand_center) + t
        # Beyond this the object cannot come within the contact distance of the hand or of the
        # volume its fingers sweep, so the pose is valid and closes on air.
        free = np.linalg.norm(hc - self.obj_center, axis=1) > self.hand_radius + self.obj_radius + self.reach
        pen = np.zeros(len(poses), dtype=bool)
        todo = np.flatnonzero(~free)
        if len(todo) == 0 or len(self.probes) == 0:
            return free, pen
        shape = np.array(self.depth_grid.shape)
        # A probe certifies a pose when the grid says it lies this deep inside a part (see module doc).
        # (1 µm covers float32 rounding of the probe positions.)
        need = -self.probe_depth - self.cell * np.sqrt(3.0) / 2.0 - 1e-6
        flat = self.depth_grid.ravel()
        s0, s1 = int(shape[1] * shape[2]), int(shape[2])
        hi = (shape - 1).astype(np.float32)[None, :, None]
        Rt = (R.astype(np.float32) / np.float32(self.cell))  # probes to grid units, per pose
        off = ((t - self.origin) / self.cell).astype(np.float32)[:, :, None]
        # Probes in groups, the ones nearest the fingertips first (they enter the object first on an
        # approach); a certified pose leaves the batch, so most poses see only the first groups. The
        # result does not depend on the order: a pose is certified when any probe certifies it.
        for g in self._probe_groups:
            if len(todo) == 0:
                break
            u = np.floor(Rt[todo] @ g.T + off[todo])  # (n, 3, m) cell indices, as floats
            inside = ((u >= 0) & (u <= hi)).all(axis=1)
            np.clip(u, 0, hi, out=u)
            ijk = u.astype(np.int32)
            lin = ijk[:, 0] * s0 + ijk[:, 1] * s1 + ijk[:, 2]
            hit = (inside & (flat[lin] <= need)).any(axis=1)
            pen[todo[hit]] = True
            todo = todo[~hit]
        return free, pen
