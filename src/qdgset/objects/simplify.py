"""Downsample meshes above a file-size threshold by quadric decimation, recording the shape error.

The QDGset paper downsamples every mesh over 300 kB below it. The size measured here is that of the
mesh written as **binary STL**: 84 bytes of header plus 50 bytes per triangle, whatever format the
dataset later writes, so the rule depends on the geometry only (300 kB ⇔ at most 5,998 triangles).
Decimation is fast_simplification's quadric edge collapse; the shape error is the symmetric
Hausdorff distance between points sampled on both surfaces and the other surface, reported in metres
and relative to the bounding-box diagonal of the original.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import trimesh

from qdgset.errors import MeshError
from qdgset.objects.repair import repair_mesh

#: The paper's threshold (bytes), 300 kB.
PAPER_MAX_BYTES = 300_000
_STL_HEADER = 84
_STL_PER_FACE = 50


def stl_size_bytes(mesh_or_faces: trimesh.Trimesh | int) -> int:
    """Size in bytes of the mesh (or of that many triangles) written as binary STL."""
    n = mesh_or_faces if isinstance(mesh_or_faces, (int, np.integer)) else len(mesh_or_faces.faces)
    return _STL_HEADER + _STL_PER_FACE * int(n)


def max_faces_for_bytes(max_bytes: int = PAPER_MAX_BYTES) -> int:
    """The largest triangle count whose binary STL fits in ``max_bytes``."""
    n = (int(max_bytes) - _STL_HEADER) // _STL_PER_FACE
    if n < 4:
        raise MeshError(f"max_bytes={max_bytes} leaves room for fewer than 4 triangles")
    return n


@dataclass
class ShapeError:
    """Distances (m) between two surfaces from ``samples`` points drawn on each."""

    hausdorff: float  # symmetric: max over both directions
    mean: float  # mean of both directions' point-to-surface distances
    diagonal: float  # bounding-box diagonal of the reference surface
    samples: int

    @property
    def hausdorff_rel(self) -> float:
        return self.hausdorff / self.diagonal if self.diagonal > 0 else float("nan")

    @property
    def mean_rel(self) -> float:
        return self.mean / self.diagonal if self.diagonal > 0 else float("nan")


def shape_error(reference: trimesh.Trimesh, other: trimesh.Trimesh, *, samples: int = 5000, seed: int = 0) -> ShapeError:
    """Symmetric sampled Hausdorff and mean surface distance between ``reference`` and ``other``.

    ``samples`` points are drawn uniformly by area on each surface (deterministic from ``seed``) and
    their exact distance to the other surface is computed; the Hausdorff value is a lower bound of
    the true one that converges with ``samples``.
    """
    pa, _ = trimesh.sample.sample_surface(reference, samples, seed=seed)
    pb, _ = trimesh.sample.sample_surface(other, samples, seed=seed + 1)
    _, dab, _ = trimesh.proximity.closest_point(other, pa)
    _, dba, _ = trimesh.proximity.closest_point(reference, pb)
    dab = np.asarray(dab)
    dba = np.asarray(dba)
    diag = float(np.linalg.norm(reference.extents))
    return ShapeError(
        hausdorff=float(max(dab.max(), dba.max())),
        mean=float(0.5 * (dab.mean() + dba.mean())),
        diagonal=diag,
        samples=int(samples),
    )


@dataclass
class SimplifyReport:
    """What :func:`simplify_to_size` did. Sizes in bytes of binary STL, distances in metres."""

    simplified: bool
    max_bytes: int
    faces_before: int
    faces_after: int
    bytes_before: int
    bytes_after: int
    hausdorff: float = 0.0
    hausdorff_rel: float = 0.0  # relative to the original's bounding-box diagonal
    mean_distance: float = 0.0
    mean_distance_rel: float = 0.0
    diagonal: float = 0.0
    samples: int = 0
    watertight_before: bool = False
    watertight_after: bool = False
    method: str = "none"

    def to_dict(self) -> dict:
        return asdict(self)


def simplify_to_faces(mesh: trimesh.Trimesh, target_faces: int, *, aggressiveness: float = 7.0) -> trimesh.Trimesh:
    """Quadric decimation of ``mesh`` to at most ``target_faces`` triangles (cleaned afterwards).

    Raises MeshError where decimation cannot reach the target or leaves no surface.
    """
    import fast_simplification

    if target_faces < 4:
        raise MeshError(f"cannot simplify to {target_faces} faces")
    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    f = np.ascontiguousarray(mesh.faces, dtype=np.int32)
    target = int(target_faces)
    out = None
    for _ in range(6):  # the decimator can stop a little above its target; aim lower and retry
        nv, nf = fast_simplification.simplify(v, f, target_count=target, agg=aggressiveness)
        out, _ = repair_mesh(trimesh.Trimesh(nv, nf, process=False), fill_holes=False)
        if 0 < len(out.faces) <= target_faces:
            return out
        if len(out.faces) == 0:
            break
        target = max(4, int(target * target_faces / len(out.faces) * 0.98))
    got = 0 if out is None else len(out.faces)
    raise MeshError(f"quadric decimation could not bring {len(mesh.faces):,} faces down to {target_faces:,} (got {got:,})")


def simplify_to_size(
    mesh: trimesh.Trimesh,
    max_bytes: int = PAPER_MAX_BYTES,
    *,
    measure_error: bool = True,
    samples: int = 5000,
    seed: int = 0,
    aggressiveness: float = 7.0,
    keep_watertight: bool = True,
) -> tuple[trimesh.Trimesh, SimplifyReport]:
    """Return ``mesh`` (unchanged copy) when its binary STL fits in ``max_bytes``, else a quadric
    decimation of it that fits, with the shape error measured against the original.

    With ``keep_watertight``, a watertight input whose decimation is not watertight (the decimator
    occasionally folds a fin) is decimated again less aggressively (3, 1, 0) until it is; the first
    result is kept where none is. The mesh frame is unchanged (no re-centring or rescaling).
    """
    limit = max_faces_for_bytes(max_bytes)
    n = len(mesh.faces)
    rep = SimplifyReport(
        simplified=False,
        max_bytes=int(max_bytes),
        faces_before=n,
        faces_after=n,
        bytes_before=stl_size_bytes(n),
        bytes_after=stl_size_bytes(n),
        watertight_before=bool(mesh.is_watertight),
        watertight_after=bool(mesh.is_watertight),
        diagonal=float(np.linalg.norm(mesh.extents)),
    )
    if n <= limit:
        return mesh.copy(), rep
    out = simplify_to_faces(mesh, limit, aggressiveness=aggressiveness)
    if keep_watertight and mesh.is_watertight and not out.is_watertight:
        for agg in (a for a in (3.0, 1.0, 0.0) if a < aggressiveness):
            try:
                again = simplify_to_faces(mesh, limit, aggressiveness=agg)
            except MeshError:
                continue
            if again.is_watertight:
                out, aggressiveness = again, agg
                break
    rep.simplified = True
    rep.method = f"quadric (fast_simplification, agg={aggressiveness:g})"
    rep.faces_after = len(out.faces)
    rep.bytes_after = stl_size_bytes(out)
    rep.watertight_after = bool(out.is_watertight)
    if measure_error:
        err = shape_error(mesh, out, samples=samples, seed=seed)
        rep.hausdorff, rep.mean_distance = err.hausdorff, err.mean
        rep.hausdorff_rel, rep.mean_distance_rel = err.hausdorff_rel, err.mean_rel
        rep.samples = err.samples
    return out, rep
