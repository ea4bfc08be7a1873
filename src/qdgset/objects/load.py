"""Load a mesh file into a single ``trimesh.Trimesh`` in metres, with checks that fail clearly.

Every failure is a :class:`qdgset.errors.MeshError` naming the file and the problem.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh

from qdgset.errors import MeshError

#: Meshes with more faces than this are refused before any expensive processing (override per call).
DEFAULT_MAX_FACES = 1_000_000
#: Files larger than this are refused before parsing (bytes).
DEFAULT_MAX_FILE_BYTES = 512 * 1024 * 1024


def load_mesh(
    path: str | os.PathLike,
    *,
    max_faces: int = DEFAULT_MAX_FACES,
    max_file_bytes: int = DEFAULT_MAX_FILE_BYTES,
) -> trimesh.Trimesh:
    """Read ``path`` (any format trimesh reads) as one triangle mesh, vertices in metres.

    Scenes are flattened with their transforms applied. Raises MeshError when the file is missing,
    empty, not a mesh, or the mesh fails :func:`check_mesh`.
    """
    p = Path(path)
    if not p.exists():
        raise MeshError(f"{p}: no such file")
    if p.is_dir():
        raise MeshError(f"{p}: is a directory, not a mesh file")
    size = p.stat().st_size
    if size == 0:
        raise MeshError(f"{p}: empty file")
    if size > max_file_bytes:
        raise MeshError(f"{p}: file is {size / 1e6:.0f} MB, above the {max_file_bytes / 1e6:.0f} MB limit")
    try:
        loaded = trimesh.load(str(p), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for garbage input
        raise MeshError(f"{p}: not a readable mesh ({type(exc).__name__}: {exc})") from exc
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        loaded = trimesh.util.concatenate(geoms) if geoms else None
    if not isinstance(loaded, trimesh.Trimesh):
        raise MeshError(f"{p}: contains no triangle mesh")
    check_mesh(loaded, name=str(p), max_faces=max_faces)
    mesh = loaded.copy()
    mesh.merge_vertices()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    check_mesh(mesh, name=str(p), max_faces=max_faces)
    return mesh


def check_mesh(mesh: trimesh.Trimesh, *, name: str = "mesh", max_faces: int = DEFAULT_MAX_FACES) -> None:
    """Raise MeshError unless ``mesh`` is usable: non-empty, finite, under ``max_faces``, with volume."""
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise MeshError(f"{name}: mesh has no faces")
    if len(mesh.faces) > max_faces:
        raise MeshError(f"{name}: {len(mesh.faces):,} faces, above the limit of {max_faces:,} (simplify it first)")
    v = np.asarray(mesh.vertices)
    if not np.all(np.isfinite(v)):
        bad = int((~np.isfinite(v)).any(axis=1).sum())
        raise MeshError(f"{name}: {bad} vertices are NaN or infinite")
    if np.asarray(mesh.faces).max() >= len(v):
        raise MeshError(f"{name}: faces reference missing vertices")
    extent = v.max(axis=0) - v.min(axis=0)
    if np.sort(extent)[1] <= 1e-6 or np.linalg.matrix_rank(v - v.mean(axis=0), tol=1e-7) < 3:
        raise MeshError(f"{name}: mesh is flat or degenerate (extents {np.round(extent, 6).tolist()} m), it has no volume")
    try:
        hull_volume = float(mesh.convex_hull.volume)
    except Exception as exc:
        raise MeshError(f"{name}: cannot compute a convex hull ({exc})") from exc
    if hull_volume <= 1e-12:
        raise MeshError(f"{name}: zero volume")
