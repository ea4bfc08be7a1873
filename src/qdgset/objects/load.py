"""Load a mesh file (OBJ, STL, PLY, OFF, GLB/GLTF, or a URDF naming meshes) into one
``trimesh.Trimesh`` in metres, with checks that fail clearly and repairs that are recorded.

Every failure is a :class:`qdgset.errors.MeshError` naming the file and the problem. The order is:

1. file checks before parsing: missing, a directory, empty, too large, an unsupported extension;
2. a header sniff per format that refuses binary garbage, truncated binary STL and meshes above the
   face limit *before* the (expensive) parse: a 2M-face STL is refused after reading 84 bytes;
3. the parse (trimesh; URDFs by :func:`load_urdf_mesh`), scenes flattened with their transforms;
4. unit conversion (``units``), :func:`check_mesh` on the raw mesh (non-finite, flat, no volume,
   absurd extents, face limit);
5. :func:`qdgset.objects.repair.repair_mesh` where ``repair`` is set, then :func:`check_mesh` again.

:func:`load_object_mesh` returns the mesh and a :class:`MeshReport` of what was done;
:func:`load_mesh` returns the mesh only. Loaded meshes are geometry only (no texture or colours).
"""

from __future__ import annotations

import io
import json
import os
import re
import struct
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from qdgset.errors import MeshError
from qdgset.objects.repair import RepairRecord, edge_counts, geometry_only, repair_mesh

#: Meshes with more faces than this are refused before any expensive processing (override per call).
DEFAULT_MAX_FACES = 1_000_000
#: Files larger than this are refused before parsing (bytes).
DEFAULT_MAX_FILE_BYTES = 512 * 1024 * 1024
#: A graspable object larger than this (largest extent, metres) is taken to be in the wrong units.
MAX_EXTENT_M = 3.0
#: Below this largest extent (metres) a loaded object gets a warning (wrong units, or a crumb).
MIN_EXTENT_M = 0.005

#: Extensions read here (lower case), with the name used in messages.
SUPPORTED_FORMATS = {
    ".obj": "OBJ",
    ".stl": "STL",
    ".ply": "PLY",
    ".off": "OFF",
    ".glb": "GLB",
    ".gltf": "glTF",
    ".wrl": "VRML",
    ".urdf": "URDF",
}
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
    _check_finite(raw, str(p))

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
        raw = _scaled(raw, total)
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
    _check_finite(mesh, name)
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


# ----------------------------------------------------------------------------------------------
# reading one file


def read_mesh_file(
    path: str | os.PathLike,
    *,
    max_faces: int = DEFAULT_MAX_FACES,
    max_file_bytes: int = DEFAULT_MAX_FILE_BYTES,
) -> trimesh.Trimesh:
    """Parse a mesh file as it is (file units, no repair, no checks beyond the file and header ones).

    Scenes are flattened with their node transforms applied. Raises MeshError for a missing, empty,
    too large, unsupported, garbage, truncated or face-less file, and for more than ``max_faces``
    faces where the header tells (STL, PLY, OFF, GLB/glTF, OBJ face lines).
    """
    p = Path(path)
    size = _check_file(p, max_file_bytes)
    ext = p.suffix.lower()
    if ext not in SUPPORTED_FORMATS or ext == ".urdf":
        supported = ", ".join(SUPPORTED_FORMATS)
        raise MeshError(f"{p}: unsupported file type {ext or '(no extension)'!r} (supported: {supported})")
    fmt = SUPPORTED_FORMATS[ext]
    n_faces = _sniff(p, ext, size)
    if n_faces is not None and n_faces > max_faces:
        raise MeshError(
            f"{p}: {n_faces:,} faces, above the limit of {max_faces:,}; refused before loading "
            f"(simplify it first, or raise max_faces)"
        )
    if ext == ".wrl":  # trimesh has no VRML reader
        from qdgset.objects.vrml import load_vrml

        return load_vrml(p)
    kwargs = {"skip_materials": True} if ext == ".obj" else {}
    source: str | io.BytesIO = str(p)
    if ext == ".stl" and n_faces is not None and size > 84 + 50 * n_faces:
        # binary STL with bytes after the last triangle: trimesh refuses it, so hand it just the triangles
        with open(p, "rb") as fh:
            source = io.BytesIO(fh.read(84 + 50 * n_faces))
    try:
        loaded = trimesh.load(source, file_type=ext.lstrip("."), process=False, **kwargs)
    except MeshError:
        raise
    except Exception as exc:  # trimesh raises many types for garbage input
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise MeshError(f"{p}: not a readable {fmt} file ({type(exc).__name__}: {msg[:200]})") from exc
    return _to_single_mesh(loaded, p, fmt)


def estimate_face_count(path: str | os.PathLike) -> int | None:
    """Number of triangles the file declares, read from its header without parsing it (None: unknown).

    OBJ counts face lines (polygons count once). Raises MeshError where the header itself is broken.
    """
    p = Path(path)
    size = _check_file(p, DEFAULT_MAX_FILE_BYTES)
    return _sniff(p, p.suffix.lower(), size)


def _check_file(p: Path, max_file_bytes: int) -> int:
    if not p.exists():
        raise MeshError(f"{p}: no such file")
    if p.is_dir():
        raise MeshError(f"{p}: is a directory, not a mesh file")
    size = p.stat().st_size
    if size == 0:
        raise MeshError(f"{p}: empty file")
    if size > max_file_bytes:
        raise MeshError(f"{p}: file is {size / 1e6:.0f} MB, above the {max_file_bytes / 1e6:.0f} MB limit")
    return size


def _looks_binary(head: bytes) -> bool:
    if b"\x00" in head:
        return True
    text = sum(1 for b in head if b in (9, 10, 13) or 32 <= b < 127)
    return len(head) > 0 and text / len(head) < 0.9


_OBJ_FACE = re.compile(rb"^[ \t]*f[ \t]", re.M)


def _sniff(p: Path, ext: str, size: int) -> int | None:
    """Cheap per-format header checks; the declared triangle count where the header gives it."""
    with open(p, "rb") as fh:
        head = fh.read(65536)
    if ext == ".stl":
        return _sniff_stl(p, head, size)
    if ext in (".obj", ".off"):
        if _looks_binary(head[:4096]):
            raise MeshError(f"{p}: binary data, not a text {SUPPORTED_FORMATS[ext]} file (corrupt or wrong extension)")
        if ext == ".off":
            return _sniff_off(p, head)
        data = p.read_bytes()
        return len(_OBJ_FACE.findall(data))
    if ext == ".ply":
        return _sniff_ply(p, head)
    if ext == ".glb":
        return _sniff_glb(p, head, size)
    if ext == ".gltf":
        if _looks_binary(head[:4096]):
            raise MeshError(f"{p}: binary data, not a glTF JSON file (corrupt or wrong extension)")
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise MeshError(f"{p}: not valid glTF JSON ({exc})") from exc
        return _gltf_faces(p, doc)
    return None


def _sniff_stl(p: Path, head: bytes, size: int) -> int | None:
    if size >= 84:
        (count,) = struct.unpack("<I", head[80:84])
        expected = 84 + 50 * count
        if size == expected:
            if count == 0:
                raise MeshError(f"{p}: binary STL with no triangles")
            return count
    else:
        count, expected = None, None
    stripped = head.lstrip()
    if stripped[:5].lower() == b"solid" and not _looks_binary(head[:4096]):
        return None  # ASCII STL: trimesh parses it, a short file fails there
    if count is None:
        raise MeshError(f"{p}: truncated or not an STL file ({size} bytes, shorter than a binary STL header)")
    if size < expected:
        raise MeshError(
            f"{p}: truncated or corrupt binary STL: its header announces {count:,} triangles "
            f"({expected:,} bytes) but the file has {size:,} bytes"
        )
    # longer than announced: trailing bytes after the triangles (some exporters pad); trust the count
    if count == 0:
        raise MeshError(f"{p}: not an STL file: no ASCII 'solid' header and a binary header announcing 0 triangles")
    return count


def _sniff_off(p: Path, head: bytes) -> int | None:
    lines = [ln.split(b"#")[0].strip() for ln in head.splitlines()]
    lines = [ln for ln in lines if ln]
    if not lines or not lines[0].upper().startswith((b"OFF", b"COFF", b"NOFF", b"CNOFF", b"STOFF")):
        raise MeshError(f"{p}: not an OFF file (no 'OFF' header)")
    first = lines[0].split()
    counts = first[1:] if len(first) > 1 else (lines[1].split() if len(lines) > 1 else [])
    try:
        return int(counts[1])
    except (IndexError, ValueError):
        raise MeshError(f"{p}: broken OFF header (expected 'vertices faces edges' counts)") from None


_PLY_ELEMENT = re.compile(rb"^element\s+(\w+)\s+(\d+)", re.M)


def _sniff_ply(p: Path, head: bytes) -> int | None:
    if not head.startswith(b"ply"):
        raise MeshError(f"{p}: not a PLY file (no 'ply' magic; corrupt or wrong extension)")
    end = head.find(b"end_header")
    if end < 0:
        raise MeshError(f"{p}: broken PLY file: no 'end_header' in its first 64 kB")
    elements = {k.decode(): int(n) for k, n in _PLY_ELEMENT.findall(head[:end])}
    faces = elements.get("face", 0)
    if faces == 0:
        raise MeshError(f"{p}: PLY holds {elements.get('vertex', 0):,} points and no faces (a point cloud, not a mesh)")
    return faces


def _sniff_glb(p: Path, head: bytes, size: int) -> int | None:
    if len(head) < 20 or head[:4] != b"glTF":
        raise MeshError(f"{p}: not a GLB file (bad magic; corrupt or wrong extension)")
    _, _version, length = struct.unpack("<4sII", head[:12])
    if length > size:
        raise MeshError(f"{p}: truncated GLB: header announces {length:,} bytes, file has {size:,}")
    chunk_len, chunk_type = struct.unpack("<II", head[12:20])
    if chunk_type != 0x4E4F534A:  # 'JSON'
        raise MeshError(f"{p}: broken GLB: first chunk is not JSON")
    with open(p, "rb") as fh:
        fh.seek(20)
        raw = fh.read(chunk_len)
    try:
        doc = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MeshError(f"{p}: broken GLB: its JSON chunk does not parse ({exc})") from exc
    return _gltf_faces(p, doc)


def _gltf_faces(p: Path, doc: dict) -> int | None:
    try:
        accessors = doc.get("accessors", [])
        total = 0
        for mesh in doc.get("meshes", []):
            for prim in mesh.get("primitives", []):
                if prim.get("mode", 4) != 4:
                    continue
                if "indices" in prim:
                    total += int(accessors[prim["indices"]]["count"]) // 3
                else:
                    total += int(accessors[prim["attributes"]["POSITION"]]["count"]) // 3
        return total
    except (KeyError, IndexError, TypeError, ValueError, AttributeError):
        raise MeshError(f"{p}: broken glTF: meshes reference missing accessors") from None


def _to_single_mesh(loaded, p: Path, fmt: str) -> trimesh.Trimesh:
    if isinstance(loaded, trimesh.Scene):
        geoms = list(loaded.dump())
    else:
        geoms = [loaded]
    meshes = [g for g in geoms if isinstance(g, trimesh.Trimesh) and len(g.faces) > 0]
    if not meshes:
        points = [g for g in geoms if isinstance(g, trimesh.PointCloud)]
        if points:
            n = sum(len(g.vertices) for g in points)
            raise MeshError(f"{p}: holds {n:,} points and no faces (a point cloud or a truncated file), not a mesh")
        if any(isinstance(g, trimesh.path.Path) for g in geoms if g is not None):
            raise MeshError(f"{p}: holds curves/paths, not a surface mesh")
        raise MeshError(f"{p}: contains no triangles (empty, truncated, or not a valid {fmt} file)")
    if len(meshes) == 1:
        return geometry_only(meshes[0])
    return geometry_only(trimesh.util.concatenate([geometry_only(m) for m in meshes]))


def _check_finite(mesh: trimesh.Trimesh, name: str) -> None:
    v = np.asarray(mesh.vertices)
    if v.size and not np.all(np.isfinite(v)):
        bad = int((~np.isfinite(v)).any(axis=1).sum())
        raise MeshError(f"{name}: {bad} vertices are NaN or infinite")


def _scaled(mesh: trimesh.Trimesh, s: np.ndarray) -> trimesh.Trimesh:
    faces = np.asarray(mesh.faces)
    if np.prod(np.sign(s)) < 0:  # a mirror: keep the faces pointing outwards
        faces = faces[:, ::-1]
    return trimesh.Trimesh(vertices=np.asarray(mesh.vertices) * s, faces=faces, process=False)


# ----------------------------------------------------------------------------------------------
# URDF


def load_urdf_mesh(
    path: str | os.PathLike,
    *,
    prefer: str = "collision",
    max_faces: int = DEFAULT_MAX_FACES,
    max_file_bytes: int = DEFAULT_MAX_FILE_BYTES,
) -> tuple[trimesh.Trimesh, dict]:
    """All geometry of a URDF as one mesh in the root link frame (joints at zero), and what was used.

    Per link, the ``collision`` elements are used when there are any, else the ``visual`` ones
    (``prefer="visual"`` reverses that). Each element's ``origin`` (xyz, rpy) and mesh ``scale`` are
    applied; mesh file names may be relative to the URDF folder, absolute, ``file://`` or
    ``package://PKG/...`` (searched in the URDF folder, its parents and ``$ROS_PACKAGE_PATH``).
    Boxes, cylinders and spheres become meshes. The returned info holds ``geometry`` (collision or
    visual), ``meshes`` (resolved files), ``links`` and the URDF's ``mass_kg`` (sum over links; often
    a placeholder in such files).
    """
    p = Path(path)
    _check_file(p, max_file_bytes)
    if prefer not in ("collision", "visual"):
        raise MeshError(f"{p}: prefer must be 'collision' or 'visual', not {prefer!r}")
    try:
        root = ET.parse(p).getroot()
    except ET.ParseError as exc:
        raise MeshError(f"{p}: not valid URDF XML ({exc})") from exc
    if root.tag != "robot":
        raise MeshError(f"{p}: not a URDF (root element <{root.tag}>, expected <robot>)")
    links = {ln.get("name"): ln for ln in root.findall("link")}
    if not links:
        raise MeshError(f"{p}: URDF has no <link>")
    link_tf = _link_transforms(root, links, p)

    other = "visual" if prefer == "collision" else "collision"
    parts: list[trimesh.Trimesh] = []
    used_files: list[str] = []
    kinds: set[str] = set()
    mass = 0.0
    has_mass = False
    total_faces = 0
    for name, link in links.items():
        inertial = link.find("inertial/mass")
        if inertial is not None and inertial.get("value") is not None:
            try:
                mass += float(inertial.get("value"))
                has_mass = True
            except ValueError:
                pass
        elems = [e for e in link.findall(prefer) if e.find("geometry") is not None]
        kind = prefer
        if not elems:
            elems = [e for e in link.findall(other) if e.find("geometry") is not None]
            kind = other
        for elem in elems:
            geom = elem.find("geometry")
            m, file = _urdf_geometry(geom, p, max_faces=max_faces, max_file_bytes=max_file_bytes)
            if m is None:
                continue
            total_faces += len(m.faces)
            if total_faces > max_faces:
                raise MeshError(f"{p}: its meshes hold more than {max_faces:,} faces (simplify them first)")
            m.apply_transform(link_tf[name] @ _origin(elem.find("origin"), p))
            parts.append(m)
            kinds.add(kind)
            if file:
                used_files.append(file)
    if not parts:
        raise MeshError(f"{p}: URDF has no collision or visual geometry")
    mesh = geometry_only(trimesh.util.concatenate(parts)) if len(parts) > 1 else geometry_only(parts[0])
    info = {
        "geometry": "+".join(sorted(kinds)),
        "meshes": used_files,
        "links": list(links),
        "parts": len(parts),
        "mass_kg": mass if has_mass else None,
        "robot": root.get("name"),
    }
    return mesh, info


def resolve_urdf_path(filename: str, urdf_path: str | os.PathLike) -> Path:
    """The file a URDF mesh ``filename`` names (relative, absolute, file:// or package://)."""
    urdf_path = Path(urdf_path)
    base = urdf_path.resolve().parent
    candidates: list[Path] = []
    if filename.startswith("package://"):
        rest = filename[len("package://") :]
        pkg, _, rel = rest.partition("/")
        candidates += [base / rel, base / pkg / rel]
        for a in [base, *base.parents]:
            if a.name == pkg:
                candidates.append(a / rel)
            candidates.append(a / pkg / rel)
        for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep):
            if d:
                candidates.append(Path(d) / pkg / rel)
    elif filename.startswith("file://"):
        candidates.append(Path(filename[len("file://") :]))
    else:
        fp = Path(filename)
        candidates.append(fp if fp.is_absolute() else base / fp)
    for c in candidates:
        if c.is_file():
            return c
    tried = ", ".join(str(c) for c in candidates[:4])
    raise MeshError(f"{urdf_path}: mesh {filename!r} not found (tried {tried}{', ...' if len(candidates) > 4 else ''})")


def _floats(text: str | None, n: int, default: list[float], where: str) -> np.ndarray:
    if text is None or not text.strip():
        return np.array(default, dtype=float)
    try:
        vals = [float(x) for x in text.split()]
    except ValueError:
        raise MeshError(f"{where}: cannot read numbers from {text!r}") from None
    if len(vals) == 1 and n == 3:
        vals = vals * 3
    if len(vals) != n or not np.all(np.isfinite(vals)):
        raise MeshError(f"{where}: expected {n} finite numbers, got {text!r}")
    return np.array(vals, dtype=float)


def _origin(elem, p: Path) -> np.ndarray:
    if elem is None:
        return np.eye(4)
    xyz = _floats(elem.get("xyz"), 3, [0, 0, 0], f"{p}: origin xyz")
    rpy = _floats(elem.get("rpy"), 3, [0, 0, 0], f"{p}: origin rpy")
    # URDF: fixed-axis roll about x, then pitch about y, then yaw about z: R = Rz(yaw) Ry(pitch) Rx(roll)
    T = trimesh.transformations.euler_matrix(rpy[0], rpy[1], rpy[2], axes="sxyz")
    T[:3, 3] = xyz
    return T


def _link_transforms(root, links: dict, p: Path) -> dict:
    """Each link's pose in the root link frame with every joint at zero."""
    parent_of: dict[str, tuple[str, np.ndarray]] = {}
    for j in root.findall("joint"):
        par, ch = j.find("parent"), j.find("child")
        if par is None or ch is None:
            continue
        parent_of[ch.get("link")] = (par.get("link"), _origin(j.find("origin"), p))
    tf: dict[str, np.ndarray] = {}

    def pose(name: str, depth: int = 0) -> np.ndarray:
        if name in tf:
            return tf[name]
        if depth > len(links) + 1:
            raise MeshError(f"{p}: URDF joints form a loop")
        if name not in parent_of or parent_of[name][0] not in links:
            T = np.eye(4)
        else:
            par, T_j = parent_of[name]
            T = pose(par, depth + 1) @ T_j
        tf[name] = T
        return T

    for name in links:
        pose(name)
    return tf


def _urdf_geometry(geom, p: Path, *, max_faces: int, max_file_bytes: int):
    mesh_el = geom.find("mesh")
    if mesh_el is not None:
        fname = mesh_el.get("filename")
        if not fname:
            raise MeshError(f"{p}: <mesh> without a filename")
        file = resolve_urdf_path(fname, p)
        if file.suffix.lower() == ".urdf":
            raise MeshError(f"{p}: mesh {fname!r} is itself a URDF")
        m = read_mesh_file(file, max_faces=max_faces, max_file_bytes=max_file_bytes)
        _check_finite(m, str(file))
        s = _floats(mesh_el.get("scale"), 3, [1, 1, 1], f"{p}: mesh scale of {fname}")
        if np.any(s == 0):
            raise MeshError(f"{p}: mesh scale of {fname} has a zero")
        if not np.allclose(s, 1.0):
            m = _scaled(m, s)
        return m, str(file)
    box = geom.find("box")
    if box is not None:
        size = _floats(box.get("size"), 3, [0, 0, 0], f"{p}: box size")
        return trimesh.creation.box(extents=size), None
    cyl = geom.find("cylinder")
    if cyl is not None:
        r = _floats(cyl.get("radius"), 1, [0], f"{p}: cylinder radius")[0]
        h = _floats(cyl.get("length"), 1, [0], f"{p}: cylinder length")[0]
        return trimesh.creation.cylinder(radius=r, height=h, sections=48), None
    sph = geom.find("sphere")
    if sph is not None:
        r = _floats(sph.get("radius"), 1, [0], f"{p}: sphere radius")[0]
        return trimesh.creation.icosphere(subdivisions=3, radius=r), None
    cap = geom.find("capsule")
    if cap is not None:
        r = _floats(cap.get("radius"), 1, [0], f"{p}: capsule radius")[0]
        h = _floats(cap.get("length"), 1, [0], f"{p}: capsule length")[0]
        return trimesh.creation.capsule(height=h, radius=r), None
    return None, None
