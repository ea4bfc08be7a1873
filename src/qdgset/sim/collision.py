"""A vectorised, conservative pre-screen for the penetration query of the open hand.

MuJoCo's exact query (``mj_collision`` per pose) costs tens of microseconds on a decomposed scan.
Most poses a search proposes are either far from the object or deep inside it; both can be decided
for a whole batch with numpy, and only the rest goes to MuJoCo:

- **certainly free**: the bounding sphere of the hand and of the volume its fingers sweep while
  closing misses the object's bounding sphere (so the pose is valid and closes on air);
- **certainly penetrating**: a probe point lying at least ``probe_depth`` inside one of the hand's
  convex hulls also lies, according to a depth grid of the object's convex parts, at least
  ``probe_depth`` inside one part. Those two convex shapes then share a ball of that radius, so their
  penetration depth (what MuJoCo reports for the pair) is at least ``probe_depth`` > the protocol's
  tolerance. The grid stores, at each cell centre, the depth inside the deepest part (the max of its
  face-plane distances, exact inside a convex polytope); a point at distance ≤ ``h·√3/2`` from the
  centre differs by at most that much (1-Lipschitz), which the test subtracts.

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
    depth_grid: np.ndarray  # signed depth at cell centres: negative inside a part (m)
    probes: np.ndarray  # (M,3) points deep inside the open hand, gripper frame
    probe_depth: float
    hand_center: np.ndarray
    hand_radius: float
    obj_center: np.ndarray
    obj_radius: float
    reach: float = 1e-3  # the protocol's contact distance: nearer than this counts as touching

    @classmethod
    def build(cls, parts: list[np.ndarray], *, probe_depth: float = 0.002, cells: int = 48,
              reach: float = 1e-3, gripper: GripperSpec | None = None) -> "PenetrationScreen":
        """Screen for an object's convex parts and ``gripper`` (default the Panda); ``reach`` (m) is
        the protocol's contact distance."""
        allv = np.concatenate(parts)
        lo, hi = allv.min(0), allv.max(0)
        cell = float((hi - lo).max() / cells)
        shape = np.maximum(np.ceil((hi - lo) / cell).astype(int), 1)
        origin = lo
        centres = [origin[i] + (np.arange(shape[i]) + 0.5) * cell for i in range(3)]
        grid = np.full(tuple(shape), np.inf)
        for part in parts:
            A, b = _halfspaces(part)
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
            _inner_points(g.hand, 0.016, probe_depth),
            _inner_points(open_left, 0.006, probe_depth),
            _inner_points(open_right, 0.006, probe_depth),
            *[_inner_points(k, 0.004, probe_depth) for k in knuckles_open],
        ])
        hand_all = np.concatenate([g.hand, open_left, open_right, shut_left, shut_right, *knuckles])
        hc = 0.5 * (hand_all.min(0) + hand_all.max(0))
        oc = 0.5 * (lo + hi)
        return cls(
            origin=origin,
            cell=cell,
            depth_grid=grid,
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
        slack = self.cell * np.sqrt(3.0) / 2.0
        for a in range(0, len(todo), 256):
            idx = todo[a : a + 256]
            pts = np.einsum("nij,mj->nmi", R[idx], self.probes) + t[idx, None, :]
            ijk = np.floor((pts - self.origin) / self.cell).astype(np.int64)
            inside = np.all((ijk >= 0) & (ijk < shape), axis=2)
            ijk = np.clip(ijk, 0, shape - 1)
            depth = self.depth_grid[ijk[..., 0], ijk[..., 1], ijk[..., 2]]
            deep = inside & (depth + slack <= -self.probe_depth)
            pen[idx] = deep.any(axis=1)
        return free, pen
