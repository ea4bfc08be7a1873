"""Safe, recorded mesh repairs: merge vertices, drop degenerate and duplicate faces, make the winding
consistent and outward, fill small (triangle and quad) holes.

Nothing here moves a vertex: the mesh frame and the shape stay what the file says. Repairs that would
change the shape (closing large holes, removing non-manifold parts) are not attempted; they are
counted in the record instead, so the caller can decide.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components


@dataclass
class RepairRecord:
    """What :func:`repair_mesh` did to a mesh, and what it found but left alone."""

    merged_vertices: int = 0
    removed_degenerate_faces: int = 0
    removed_duplicate_faces: int = 0
    removed_unreferenced_vertices: int = 0
    fixed_winding: bool = False  # faces re-oriented so that neighbours agree
    flipped_faces: int = 0  # faces flipped by the winding fix (not counting whole inverted parts)
    inverted: bool = False  # the closed mesh was inside out and has been flipped
    filled_holes: bool = False
    added_faces: int = 0
    watertight_before: bool = False
    watertight: bool = False
    separate_bodies: bool = False  # merging would have fused touching closed bodies: not merged
    non_manifold_edges: int = 0  # edges shared by more than two faces (left as they are)
    boundary_edges: int = 0  # edges with one face: open holes left after repair

    @property
    def removed_faces(self) -> int:
        """Degenerate plus duplicate faces removed."""
        return self.removed_degenerate_faces + self.removed_duplicate_faces

    @property
    def changed(self) -> bool:
        """True where the repair changed the mesh at all (merging an STL's vertices counts)."""
        return bool(
            self.merged_vertices
            or self.removed_faces
            or self.removed_unreferenced_vertices
            or self.fixed_winding
            or self.inverted
            or self.filled_holes
        )

    def to_dict(self) -> dict:
        d = asdict(self)
        d["removed_faces"] = self.removed_faces
        return d


def geometry_only(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """A plain copy of ``mesh``: float64 vertices and int64 faces, no texture, colours or caches."""
    return trimesh.Trimesh(
        vertices=np.array(mesh.vertices, dtype=np.float64),
        faces=np.array(mesh.faces, dtype=np.int64),
        process=False,
    )


def _row_keys(rows: np.ndarray) -> np.ndarray:
    """One int64 (or, for huge index ranges, void) key per row of non-negative ints, equal iff rows are."""
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    if rows.size == 0:
        return np.zeros(len(rows), dtype=np.int64)
    base = int(rows.max()) + 1
    if base ** rows.shape[1] < 2**63:
        key = np.zeros(len(rows), dtype=np.int64)
        for j in range(rows.shape[1]):
            key = key * base + rows[:, j]
        return key
    return rows.view(np.dtype((np.void, rows.dtype.itemsize * rows.shape[1]))).ravel()


def _edge_multiplicity(faces: np.ndarray) -> np.ndarray:
    """For each of the 3 n edges (faces' (0,1), (1,2), (2,0)), how many faces share it."""
    und = np.sort(np.asarray(faces, dtype=np.int64)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, inv, counts = np.unique(_row_keys(und), return_inverse=True, return_counts=True)
    return counts[inv.ravel()]


def edge_counts(mesh: trimesh.Trimesh) -> tuple[int, int]:
    """(number of boundary edges, number of non-manifold edges) of ``mesh``."""
    if len(mesh.faces) == 0:
        return 0, 0
    und = np.sort(np.asarray(mesh.faces, dtype=np.int64)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(_row_keys(und), return_counts=True)
    return int((counts == 1).sum()), int((counts > 2).sum())


def repair_mesh(
    mesh: trimesh.Trimesh,
    *,
    merge: bool = True,
    fix_winding: bool = True,
    fill_holes: bool = True,
) -> tuple[trimesh.Trimesh, RepairRecord]:
    """Return a repaired copy of ``mesh`` (geometry only) and the record of what was done.

    Steps, in order: merge coincident vertices (trimesh's tolerance, ~1e-8 m); remove faces with zero
    area and faces that repeat another face; drop unreferenced vertices; make the winding consistent
    across neighbouring faces; fill holes bounded by three or four edges; flip each closed part whose
    volume is negative. The input is not modified.

    Where the input is closed as indexed but merging would open it (a compound of closed bodies that
    touch, such as a V-HACD collision file: merging fuses their shared walls into non-manifold
    edges), the vertices are not merged and ``separate_bodies`` is recorded.
    """
    m, rec = _repair(mesh, merge=merge, fix_winding=fix_winding, fill_holes=fill_holes)
    if merge and rec.watertight_before and not rec.watertight:
        m, rec = _repair(mesh, merge=False, fix_winding=fix_winding, fill_holes=fill_holes)
        rec.separate_bodies = True
    return m, rec


def _repair(mesh: trimesh.Trimesh, *, merge: bool, fix_winding: bool, fill_holes: bool):
    rec = RepairRecord()
    m = geometry_only(mesh)
    rec.watertight_before = bool(m.is_watertight) if len(m.faces) else False

    if merge:
        n0 = len(m.vertices)
        m.merge_vertices()
        rec.merged_vertices = n0 - len(m.vertices)

    if len(m.faces):
        keep = m.nondegenerate_faces()
        rec.removed_degenerate_faces = int((~keep).sum())
        if rec.removed_degenerate_faces:
            m.update_faces(keep)
    if len(m.faces):
        # the same three vertices in any order and winding is a duplicate face
        _, first = np.unique(_row_keys(np.sort(m.faces, axis=1)), return_index=True)
        rec.removed_duplicate_faces = len(m.faces) - len(first)
        if rec.removed_duplicate_faces:
            mask = np.zeros(len(m.faces), dtype=bool)
            mask[first] = True
            m.update_faces(mask)
    n0 = len(m.vertices)
    m.remove_unreferenced_vertices()
    rec.removed_unreferenced_vertices = n0 - len(m.vertices)

    if len(m.faces) == 0:
        return m, rec

    if fix_winding:
        faces, n_flipped = orient_faces(np.asarray(m.faces))
        if n_flipped:
            m = trimesh.Trimesh(m.vertices, faces, process=False)
            rec.fixed_winding = True
            rec.flipped_faces = n_flipped

    if fill_holes and not m.is_watertight:
        new = small_hole_faces(np.asarray(m.faces))
        if len(new):
            m = trimesh.Trimesh(m.vertices, np.vstack([m.faces, new]), process=False)
            rec.added_faces = len(new)
            rec.filled_holes = True

    if fix_winding:
        faces, n_inv = outward_faces(np.asarray(m.vertices), np.asarray(m.faces))
        if n_inv:
            m = trimesh.Trimesh(m.vertices, faces, process=False)
            rec.inverted = True

    rec.watertight = bool(m.is_watertight)
    rec.boundary_edges, rec.non_manifold_edges = edge_counts(m)
    return m, rec


# ----------------------------------------------------------------------------------------------
# winding and holes with numpy/scipy (trimesh's own versions need networkx, which is not a dependency)


def _directed(tri: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per row: does triangle ``tri`` traverse the edge a -> b (rather than b -> a)?"""
    out = np.zeros(len(tri), dtype=bool)
    for i in range(3):
        out |= (tri[:, i] == a) & (tri[:, (i + 1) % 3] == b)
    return out


def _face_graph(faces: np.ndarray):
    """Face adjacency over manifold edges: (pairs (k,2), 'inconsistent' flag per pair)."""
    pairs, edges = trimesh.graph.face_adjacency(faces=faces, return_edges=True)
    if len(pairs) == 0:
        return pairs, np.zeros(0, dtype=bool)
    a, b = edges[:, 0], edges[:, 1]
    same = _directed(faces[pairs[:, 0]], a, b) == _directed(faces[pairs[:, 1]], a, b)
    return pairs, same


def orient_faces(faces: np.ndarray) -> tuple[np.ndarray, int]:
    """Flip faces so that every pair of faces sharing a (manifold) edge traverses it in opposite
    directions; in each connected patch the orientation of its lowest-numbered face is kept.
    Returns the new faces and how many were flipped."""
    faces = np.asarray(faces, dtype=np.int64)
    n = len(faces)
    pairs, inconsistent = _face_graph(faces)
    if not inconsistent.any():
        return faces, 0
    # one breadth-first traversal from a virtual node n linked to the first face of each patch
    ncomp, labels = connected_components(
        coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)), directed=False
    )
    roots = np.unique(labels, return_index=True)[1]
    rows = np.concatenate([pairs[:, 0], np.full(len(roots), n)])
    cols = np.concatenate([pairs[:, 1], roots])
    g = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n + 1, n + 1)).tocsr()
    order, pred = breadth_first_order(g, n, directed=False, return_predecessors=True)
    # parity of each tree edge (node, pred[node])
    key = np.minimum(pairs[:, 0], pairs[:, 1]) * (n + 1) + np.maximum(pairs[:, 0], pairs[:, 1])
    sort = np.argsort(key)
    key_sorted, incons_sorted = key[sort], inconsistent[sort]
    flip = np.zeros(n + 1, dtype=bool)
    nodes = order[1:]
    parents = pred[nodes]
    tree = parents != n
    k = np.minimum(nodes, parents) * (n + 1) + np.maximum(nodes, parents)
    edge_flag = np.zeros(len(nodes), dtype=bool)
    idx = np.searchsorted(key_sorted, k[tree])
    edge_flag[tree] = incons_sorted[idx]
    flag = dict(zip(nodes.tolist(), edge_flag.tolist()))
    par = dict(zip(nodes.tolist(), parents.tolist()))
    flip_l = flip.tolist()
    for node in nodes.tolist():  # breadth-first order: a parent is always settled first
        flip_l[node] = flip_l[par[node]] ^ flag[node]
    flip = np.array(flip_l[:n], dtype=bool)
    out = faces.copy()
    out[flip] = out[flip][:, ::-1]
    return out, int(flip.sum())


def outward_faces(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, int]:
    """Flip every closed connected part whose signed volume is negative (inside out).
    Open parts are left alone (their inside is undefined). Returns new faces and faces flipped."""
    faces = np.asarray(faces, dtype=np.int64)
    n = len(faces)
    if n == 0:
        return faces, 0
    pairs, _ = _face_graph(faces)
    _, labels = connected_components(
        coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)), directed=False
    )
    # parts with a boundary (or non-manifold) edge are open
    bad_face = (_edge_multiplicity(faces) != 2).reshape(-1, 3).any(axis=1)
    open_part = np.zeros(labels.max() + 1, dtype=bool)
    open_part[labels[bad_face]] = True
    v = np.asarray(vertices, dtype=float)[faces]
    vol = np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])) / 6.0
    part_vol = np.bincount(labels, weights=vol)
    inside_out = (part_vol < 0) & ~open_part
    flip = inside_out[labels]
    if not flip.any():
        return faces, 0
    out = faces.copy()
    out[flip] = out[flip][:, ::-1]
    return out, int(flip.sum())


def small_hole_faces(faces: np.ndarray, max_edges: int = 4) -> np.ndarray:
    """Faces closing each hole bounded by at most ``max_edges`` (3 or 4) boundary edges, wound to
    match their neighbours. Holes through vertices shared by several holes are left open."""
    faces = np.asarray(faces, dtype=np.int64)
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    boundary = directed[_edge_multiplicity(faces) == 1]
    if len(boundary) < 3:
        return np.zeros((0, 3), dtype=np.int64)
    out_deg = np.bincount(boundary[:, 0])
    nxt = {int(a): int(b) for a, b in boundary if out_deg[a] == 1}
    done: set[int] = set()
    new: list[list[int]] = []
    for start in list(nxt):
        if start in done:
            continue
        loop = [start]
        cur = nxt[start]
        while cur != start and cur in nxt and cur not in done and len(loop) <= max_edges:
            loop.append(cur)
            cur = nxt[cur]
        done.update(loop)
        if cur != start or not (3 <= len(loop) <= max_edges):
            continue
        # the new faces run the boundary backwards: a->b in the mesh becomes b->a in the patch
        if len(loop) == 3:
            a, b, c = loop
            new.append([a, c, b])
        else:
            a, b, c, d = loop
            new += [[a, d, c], [a, c, b]]
    return np.array(new, dtype=np.int64).reshape(-1, 3)
