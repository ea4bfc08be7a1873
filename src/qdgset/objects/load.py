"""Load a mesh file (OBJ, STL, PLY, OFF, GLB/GLTF, VRML, or a URDF naming meshes) into one
``trimesh.Trimesh`` in metres, with checks that fail clearly and repairs that are recorded.

Every failure is a :class:`qdgset.errors.MeshError` naming the file and the problem. The order is:

1. file checks before parsing: missing, a directory, empty, too large, an unsupported extension
   (:mod:`qdgset.objects.formats`);
2. a header sniff per format that refuses binary garbage, truncated binary STL and meshes above the
   face limit *before* the (expensive) parse: a 2M-face STL is refused after reading 84 bytes
   (:mod:`qdgset.objects.formats`);
3. the parse (:func:`qdgset.objects.formats.read_mesh_file`; URDFs by
   :func:`qdgset.objects.urdf.load_urdf_mesh`), scenes flattened with their transforms;
4. unit conversion (``units``), :func:`check_mesh` on the raw mesh (non-finite, flat, no volume,
   absurd extents, face limit);
5. :func:`qdgset.objects.repair.repair_mesh` where ``repair`` is set, then :func:`check_mesh` again.

:func:`load_object_mesh` returns the mesh and a :class:`MeshReport` of what was done;
:func:`load_mesh` returns the mesh only. Loaded meshes are geometry only (no texture or colours).
The format constants (:data:`SUPPORTED_FORMATS`, :data:`DEFAULT_MAX_FACES`) are importable from
here too.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from qdgset.errors import MeshError
from qdgset.objects.formats import (
    DEFAULT_MAX_FACES,
    DEFAULT_MAX_FILE_BYTES,
    SUPPORTED_FORMATS,
    check_finite,
    read_mesh_file,
    scale_mesh,
)
from qdgset.objects.repair import RepairRecord, edge_counts, geometry_only, repair_mesh
from qdgset.objects.urdf import load_urdf_mesh

__all__ = [
    "DEFAULT_MAX_FACES",
    "DEFAULT_MAX_FILE_BYTES",
    "MAX_EXTENT_M",
    "MIN_EXTENT_M",
    "SUPPORTED_FORMATS",
    "UNIT_FACTORS",
    "MeshReport",
    "check_mesh",
    "load_mesh",
    "load_object_mesh",
]

#: A graspable object larger than this (largest extent, metres) is taken to be in the wrong units.
MAX_EXTENT_M = 3.0
#: Below this largest extent (metres) a loaded object gets a warning (wrong units, or a crumb).
MIN_EXTENT_M = 0.005

#: Length units a file may be in, as the factor to metres. ``"auto"`` is also accepted (see load_object_mesh).
UNIT_FACTORS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}


@dataclass
class MeshReport:
    """What :func:`load_object_mesh` found and did. Lengths in metres."""

    path: str
    format: str
    vertices_in: int = 0
    faces_in: int = 0
    vertices: int = 0
    faces: int = 0
    units: str = "m"  # the units the file was read as ("m", "mm", ..., or "auto" when nothing was converted)
    units_converted: str | None = None  # e.g. "mm->m"
    scale: float | list[float] = 1.0  # total factor applied to the file's coordinates (units and any extra scale)
    repaired: bool = False  # whether repair ran
    repair: RepairRecord = field(default_factory=RepairRecord)
    watertight: bool = False
    non_manifold_edges: int = 0
    boundary_edges: int = 0
    extents: list[float] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    extra: dict = field(default_factory=dict)  # format specific (URDF: link, geometry kind, meshes, mass)

    # the most asked-for parts of the repair record, flat
    @property
    def merged_vertices(self) -> int:
        return self.repair.merged_vertices

    @property
    def removed_faces(self) -> int:
        return self.repair.removed_faces

    @property
    def fixed_winding(self) -> bool:
        return self.repair.fixed_winding or self.repair.inverted

    @property
    def filled_holes(self) -> bool:
        return self.repair.filled_holes

    def to_dict(self) -> dict:
        """A flat JSON-ready dict (repair fields at top level)."""
        d = asdict(self)
        rep = d.pop("repair")
        d.update(rep)
        d["removed_faces"] = self.repair.removed_faces
        d["fixed_winding"] = self.fixed_winding
        return d


# ----------------------------------------------------------------------------------------------
# public entry points


def load_object_mesh(
    path: str | os.PathLike,
    *,
    units: str = "m",
    scale: float | tuple[float, float, float] = 1.0,
    repair: bool = True,
    fill_holes: bool = True,
    max_faces: int = DEFAULT_MAX_FACES,
    max_file_bytes: int = DEFAULT_MAX_FILE_BYTES,
    max_extent: float = MAX_EXTENT_M,
    prefer: str = "collision",
) -> tuple[trimesh.Trimesh, MeshReport]:
    """Read ``path`` as one checked (and, with ``repair``, repaired) triangle mesh in metres.

    ``units`` is the length unit of the file: ``"m"`` (default), ``"cm"``, ``"mm"``, ``"in"``, or
    ``"auto"``: metres unless the largest extent exceeds ``max_extent`` (3 m), in which case the file
    is taken to be in millimetres (the usual CAD and scanner unit) and converted; the conversion is
    recorded as ``units_converted = "mm->m"``. ``scale`` is an extra factor (scalar or per axis)
    applied to the file coordinates first, e.g. ShapeNetSem's per-model unit. ``prefer`` chooses a
    URDF's ``collision`` (default) or ``visual`` geometry.

    Raises MeshError for a missing, empty, unreadable, truncated, non-finite, flat, volume-less,
    absurdly large or too detailed (> ``max_faces``) mesh.
    """
    p = Path(path)
    if units != "auto" and units not in UNIT_FACTORS:
        raise MeshError(f"{p}: unknown units {units!r} (use one of {', '.join([*UNIT_FACTORS, 'auto'])})")
    if p.suffix.lower() == ".urdf":
        raw, extra = load_urdf_mesh(p, prefer=prefer, max_faces=max_faces, max_file_bytes=max_file_bytes)
        fmt = "urdf"
    else:
        raw = read_mesh_file(p, max_faces=max_faces, max_file_bytes=max_file_bytes)
        extra = {}
        fmt = p.suffix.lower().lstrip(".")
    report = MeshReport(path=str(p), format=fmt, vertices_in=len(raw.vertices), faces_in=len(raw.faces), extra=extra)
    if len(raw.faces) > max_faces:  # formats whose header could not tell
        raise MeshError(f"{p}: {len(raw.faces):,} faces, above the limit of {max_faces:,} (simplify it first)")
    check_finite(raw, str(p))

    s = np.broadcast_to(np.asarray(scale, dtype=float), (3,))
    if not (np.all(np.isfinite(s)) and np.all(s != 0)):
        raise MeshError(f"{p}: scale must be finite and non-zero, got {scale}")
    factor = 1.0
    if units == "auto":
        largest = float(np.max(np.ptp(np.asarray(raw.vertices) * s, axis=0))) if len(raw.vertices) else 0.0
        if largest > max_extent:
            factor = UNIT_FACTORS["mm"]
            report.units_converted = "mm->m"
            report.units = "mm"
            report.warnings.append(
                f"largest extent {largest:.4g} above {max_extent:g} m: read as millimetres and converted to metres"
            )
        else:
            report.units = "m"
    else:
        factor = UNIT_FACTORS[units]
        report.units = units
        if units != "m":
            report.units_converted = f"{units}->m"
    total = s * factor
    if not np.allclose(total, 1.0):
        raw = scale_mesh(raw, total)
    report.scale = float(total[0]) if np.allclose(total, total[0]) else [float(x) for x in total]

    if repair:
        # cheap checks first (non-finite, extents, flat) so that repair never sees such a mesh
        _check_basic(raw, name=str(p), max_faces=max_faces, max_extent=max_extent)
        mesh, rec = repair_mesh(raw, fill_holes=fill_holes)
        report.repaired = True
        report.repair = rec
        check_mesh(mesh, name=str(p), max_faces=max_faces, max_extent=max_extent)
        report.watertight = rec.watertight
        report.boundary_edges, report.non_manifold_edges = rec.boundary_edges, rec.non_manifold_edges
    else:
        check_mesh(raw, name=str(p), max_faces=max_faces, max_extent=max_extent)
        mesh = geometry_only(raw)
        report.watertight = bool(mesh.is_watertight)
        report.boundary_edges, report.non_manifold_edges = edge_counts(mesh)

    report.vertices = len(mesh.vertices)
    report.faces = len(mesh.faces)
    report.extents = [float(x) for x in mesh.extents]
    if report.non_manifold_edges:
        report.warnings.append(f"{report.non_manifold_edges} non-manifold edges (shared by more than two faces)")
    if not report.watertight:
        report.warnings.append(
            f"not watertight ({report.boundary_edges} open edges): mass properties come from its convex parts"
        )
    if max(report.extents) < MIN_EXTENT_M:
        report.warnings.append(
            f"largest extent {max(report.extents) * 1000:.3g} mm is tiny: check the units (units='m' read)"
        )
    return mesh, report


def load_mesh(
    path: str | os.PathLike,
    *,
    max_faces: int = DEFAULT_MAX_FACES,
    max_file_bytes: int = DEFAULT_MAX_FILE_BYTES,
    units: str = "m",
    repair: bool = True,
    max_extent: float = MAX_EXTENT_M,
) -> trimesh.Trimesh:
    """Read ``path`` (any format of :data:`SUPPORTED_FORMATS`) as one checked, repaired triangle mesh
    in metres; see :func:`load_object_mesh`, which also returns the report."""
    mesh, _ = load_object_mesh(
        path, units=units, repair=repair, max_faces=max_faces, max_file_bytes=max_file_bytes, max_extent=max_extent
    )
    return mesh


def check_mesh(
    mesh: trimesh.Trimesh,
    *,
    name: str = "mesh",
    max_faces: int = DEFAULT_MAX_FACES,
    max_extent: float | None = MAX_EXTENT_M,
) -> None:
    """Raise MeshError unless ``mesh`` is usable: non-empty, under ``max_faces``, finite, with faces
    indexing real vertices, not larger than ``max_extent`` metres (None: no limit), not flat, with volume."""
    used = _check_basic(mesh, name=name, max_faces=max_faces, max_extent=max_extent)
    _check_volume(used, name)


def _check_basic(mesh: trimesh.Trimesh, *, name: str, max_faces: int, max_extent: float | None) -> np.ndarray:
    """Every check_mesh check but the hull volume; returns the referenced vertices."""
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise MeshError(f"{name}: mesh has no faces")
    if len(mesh.faces) > max_faces:
        raise MeshError(f"{name}: {len(mesh.faces):,} faces, above the limit of {max_faces:,} (simplify it first)")
    check_finite(mesh, name)
    v = np.asarray(mesh.vertices)
    f = np.asarray(mesh.faces)
    if f.min() < 0 or f.max() >= len(v):
        raise MeshError(f"{name}: faces reference missing vertices")
    used = v[np.unique(f)]
    extent = used.max(axis=0) - used.min(axis=0)
    if max_extent is not None and float(extent.max()) > max_extent:
        raise MeshError(
            f"{name}: largest extent is {extent.max():.4g} m (extents {np.round(extent, 4).tolist()}), above "
            f"{max_extent:g} m for a graspable object: the file is most likely in millimetres; load it with "
            f"units='mm' (or units='auto'; on the command line --units mm)"
        )
    if np.sort(extent)[1] <= 1e-6 or np.linalg.matrix_rank(used - used.mean(axis=0), tol=1e-7) < 3:
        raise MeshError(f"{name}: mesh is flat or degenerate (extents {np.round(extent, 6).tolist()} m), it has no volume")
    return used


#: Hull volumes at or below this (m³) count as zero.
_MIN_HULL_VOLUME = 1e-12
_HULL_SAMPLE = 20_000


def _check_volume(used: np.ndarray, name: str) -> None:
    pts = used
    if len(used) > _HULL_SAMPLE:
        # the hull of a subset (every k-th point plus the extreme ones) bounds the volume from below:
        # enough to pass a real object without a full hull of a million points
        idx = np.concatenate([np.arange(0, len(used), len(used) // _HULL_SAMPLE), used.argmin(0), used.argmax(0)])
        pts = used[np.unique(idx)]
    try:
        hull_volume = float(trimesh.convex.convex_hull(pts).volume)
        if hull_volume <= _MIN_HULL_VOLUME and pts is not used:
            hull_volume = float(trimesh.convex.convex_hull(used).volume)
    except Exception as exc:
        raise MeshError(f"{name}: cannot compute a convex hull ({exc})") from exc
    if hull_volume <= _MIN_HULL_VOLUME:
        raise MeshError(f"{name}: zero volume (convex hull volume {hull_volume:.3g} m³)")
