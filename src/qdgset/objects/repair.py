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


@dataclass
class RepairRecord:
    """What :func:`repair_mesh` did to a mesh, and what it found but left alone."""

    merged_vertices: int = 0
    removed_degenerate_faces: int = 0
    removed_duplicate_faces: int = 0
    removed_unreferenced_vertices: int = 0
    fixed_winding: bool = False  # faces re-oriented so that neighbours agree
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


def edge_counts(mesh: trimesh.Trimesh) -> tuple[int, int]:
    """(number of boundary edges, number of non-manifold edges) of ``mesh``."""
    if len(mesh.faces) == 0:
        return 0, 0
    _, counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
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
    across neighbouring faces; fill holes bounded by three or four edges; flip a closed mesh whose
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
        _, first = np.unique(np.sort(m.faces, axis=1), axis=0, return_index=True)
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
        before = m.faces.copy()
        try:
            trimesh.repair.fix_winding(m)
        except Exception:  # non-manifold fans can defeat the traversal: leave the winding as it is
            m.faces = before
        rec.fixed_winding = bool(len(before) == len(m.faces) and not np.array_equal(before, m.faces))

    if fill_holes and not m.is_watertight:
        n_faces = len(m.faces)
        try:
            trimesh.repair.fill_holes(m)  # triangles and quads only: never invents large surfaces
        except Exception:
            pass
        rec.added_faces = len(m.faces) - n_faces
        rec.filled_holes = rec.added_faces > 0

    if fix_winding and m.is_watertight:
        m._cache.clear()
        if float(m.volume) < 0:
            m.invert()
            m = geometry_only(m)
            rec.inverted = True

    rec.watertight = bool(m.is_watertight)
    rec.boundary_edges, rec.non_manifold_edges = edge_counts(m)
    return m, rec
