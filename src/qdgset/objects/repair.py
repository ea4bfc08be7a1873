"""Safe, recorded mesh repairs: merge vertices, drop degenerate and duplicate faces, make the winding
consistent and outward, fill small (triangle and quad) holes.

Nothing here moves a vertex: the mesh frame and the shape stay what the file says. Repairs that would
change the shape (closing large holes, removing non-manifold parts) are not attempted; they are
counted in the record instead, so the caller can decide.

The winding, hole and inversion steps are trimesh's own (:func:`trimesh.repair.fix_winding`,
:func:`~trimesh.repair.fill_holes` and :func:`~trimesh.repair.fix_inversion`, which need networkx),
run on a private copy, with three adjustments so that the result and the record do not depend on
networkx's iteration order or on trimesh's looser hole search:

- winding: each face-connected patch keeps the orientation of its lowest-numbered face (trimesh
  keeps whichever face it starts from), so ``flipped_faces`` counts the faces that disagreed with
  the first face of their patch; a patch that then turns out inside out is flipped whole by the
  inversion step and recorded as ``inverted``, not in ``flipped_faces``;
- holes: only loops of three or four boundary edges are closed (trimesh without fans), and only
  where none of the loop's vertices lies on another boundary loop, and every new face runs the
  hole's edges opposite to the faces already there; anything else stays open and is counted in
  ``boundary_edges``;
- inversion: every part (face-connected over manifold edges) that is closed and consistently wound
  on its own is flipped when its signed volume is negative, so one inside-out body of several is
  fixed without touching the others.

Winding repair is the slow step: trimesh walks the face graph in Python (roughly 0.1-0.2 ms a
face on one core, so seconds for a 20,000-face scan), but only on meshes whose winding is
inconsistent; a consistent mesh is recognised with array operations and left as it is.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import trimesh
import trimesh.repair


@dataclass
class RepairRecord:
    """What :func:`repair_mesh` did to a mesh, and what it found but left alone."""

    merged_vertices: int = 0
    removed_degenerate_faces: int = 0
    removed_duplicate_faces: int = 0
    removed_unreferenced_vertices: int = 0
    fixed_winding: bool = False  # faces re-oriented so that neighbours agree
    flipped_faces: int = 0  # faces flipped by the winding fix (not counting whole inverted parts)
    inverted: bool = False  # a closed part (or the whole mesh) was inside out and has been flipped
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
    across neighbouring faces; fill holes bounded by three or four edges (and meeting no other hole);
    flip each closed part whose volume is negative. The input is not modified.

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
        rec.flipped_faces = _fix_winding(m)
        rec.fixed_winding = rec.flipped_faces > 0

    if fill_holes and not m.is_watertight:
        rec.added_faces = _fill_small_holes(m)
        rec.filled_holes = rec.added_faces > 0

    if fix_winding:
        rec.inverted = _fix_inversion(m) > 0

    # trimesh's repairs work in place and keep some caches; hand back a fresh mesh without them
    m = geometry_only(m)
    rec.watertight = bool(m.is_watertight)
    rec.boundary_edges, rec.non_manifold_edges = edge_counts(m)
    return m, rec


# ----------------------------------------------------------------------------------------------
# winding, holes and inversion: trimesh.repair (which needs networkx), with the changes counted by
# comparing the face arrays before and after. None of the three moves or adds a vertex.


def _flipped_rows(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """Per face: does ``after`` differ from ``before`` (a flip, as faces keep their places)?"""
    return (np.asarray(after) != before).any(axis=1)


def _fix_winding(m: trimesh.Trimesh) -> int:
    """Make neighbouring faces of ``m`` (in place) traverse each shared manifold edge in opposite
    directions; in each connected patch the orientation of its lowest-numbered face is kept.
    Returns how many faces were flipped."""
    before = np.array(m.faces, dtype=np.int64)
    trimesh.repair.fix_winding(m)
    flip = _flipped_rows(before, m.faces)
    if not flip.any():
        return 0
    # trimesh starts each patch's traversal from whichever face networkx lists first, so the
    # orientation it keeps is arbitrary (for an open patch it is the final one). Re-anchor each
    # patch on its lowest-numbered face: flipping a whole patch keeps it consistent, and the
    # count then means "faces that disagreed with the first face of their patch".
    labels = trimesh.graph.connected_component_labels(m.face_adjacency, node_count=len(before))
    first = np.unique(labels, return_index=True)[1]  # labels are 0..k-1
    flip ^= flip[first][labels]
    faces = before.copy()
    faces[flip] = faces[flip][:, ::-1]
    m.faces = faces
    return int(flip.sum())


def _fill_small_holes(m: trimesh.Trimesh) -> int:
    """Close (in place) the holes of ``m`` bounded by three or four edges, wound to match their
    neighbours; larger holes, and holes that meet another hole (or open edge) at a vertex, stay
    open. Returns the number of faces added."""
    n0 = len(m.faces)
    directed = np.asarray(m.faces, dtype=np.int64)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    und = np.sort(directed, axis=1)
    _, inv, counts = np.unique(_row_keys(und), return_inverse=True, return_counts=True)
    on_boundary = counts[inv.ravel()] == 1
    boundary = directed[on_boundary]
    # a vertex of a single hole lies on two boundary edges; more means boundary loops meet there
    shared = np.bincount(boundary.ravel(), minlength=len(m.vertices)) > 2
    # without use_fan, trimesh closes only the 3- and 4-edge cycles of the boundary graph (a fan
    # over a larger, possibly non-convex hole could cross the surface); it drops zero-area faces
    trimesh.repair.fill_holes(m, use_fan=False)
    new = np.asarray(m.faces, dtype=np.int64)[n0:]
    if len(new) == 0:
        return 0
    # trimesh finds holes as a cycle basis of the boundary edges, which, where loops share
    # vertices, can mix edges of two holes and close more than there is (non-manifold edges).
    # Keep only faces of holes whose vertices are on no other loop, and that run every boundary
    # edge opposite to the face already there (i.e. agree with their neighbours).
    new_directed = new[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    keys = _row_keys(np.vstack([boundary, new_directed, np.sort(new_directed, axis=1)]))
    b_keys = keys[: len(boundary)]
    n_keys = keys[len(boundary) : len(boundary) + len(new_directed)]
    n_und = keys[len(boundary) + len(new_directed) :].reshape(-1, 3)
    reject = shared[new].any(axis=1) | np.isin(n_keys, b_keys).reshape(-1, 3).any(axis=1)
    if reject.any():
        # a quad hole is closed by two triangles that share its diagonal: drop both or neither
        reject |= np.isin(n_und, n_und[reject]).any(axis=1)
        keep = np.ones(n0 + len(new), dtype=bool)
        keep[n0:] = ~reject
        m.update_faces(keep)
    return len(m.faces) - n0


def _fix_inversion(m: trimesh.Trimesh) -> int:
    """Flip (in place) every closed, consistently wound part of ``m`` whose signed volume is
    negative. Open parts are left alone (their inside is undefined). Returns faces flipped."""
    before = np.array(m.faces, dtype=np.int64)
    trimesh.repair.fix_inversion(m, multibody=True)
    return int(_flipped_rows(before, m.faces).sum())
