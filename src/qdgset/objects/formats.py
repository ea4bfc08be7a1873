"""Mesh files one by one: the formats read, cheap checks of a file before it is parsed, and the parse.

- :data:`SUPPORTED_FORMATS`; :func:`read_mesh_file` parses one mesh file as it is (file units, no
  repair): :func:`check_file` first (missing, a folder, empty, too large), then a header sniff per
  format (:func:`sniff_face_count`) that refuses binary garbage, truncated binary STL and meshes
  above the face limit *before* the (expensive) parse: a 2M-face STL is refused after reading 84
  bytes; then trimesh (VRML by :mod:`qdgset.objects.vrml`), scenes flattened with their transforms.
- :func:`estimate_face_count`: the header's triangle count without a parse.

URDFs are read by :mod:`qdgset.objects.urdf`; units, checks and repairs by :mod:`qdgset.objects.load`.
Every failure is a :class:`qdgset.errors.MeshError` naming the file and the problem.
"""

from __future__ import annotations

import io
import json
import os
import re
import struct
from pathlib import Path

import numpy as np
import trimesh

from qdgset.errors import MeshError
from qdgset.objects.repair import geometry_only
from qdgset.objects.vrml import load_vrml

#: Meshes with more faces than this are refused before any expensive processing (override per call).
DEFAULT_MAX_FACES = 1_000_000
#: Files larger than this are refused before parsing (bytes).
DEFAULT_MAX_FILE_BYTES = 512 * 1024 * 1024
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
    size = check_file(p, max_file_bytes)
    ext = p.suffix.lower()
    if ext not in SUPPORTED_FORMATS or ext == ".urdf":
        supported = ", ".join(SUPPORTED_FORMATS)
        raise MeshError(f"{p}: unsupported file type {ext or '(no extension)'!r} (supported: {supported})")
    fmt = SUPPORTED_FORMATS[ext]
    n_faces = sniff_face_count(p, ext, size)
    if n_faces is not None and n_faces > max_faces:
        raise MeshError(
            f"{p}: {n_faces:,} faces, above the limit of {max_faces:,}; refused before loading "
            f"(simplify it first, or raise max_faces)"
        )
    if ext == ".wrl":  # trimesh has no VRML reader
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
    size = check_file(p, DEFAULT_MAX_FILE_BYTES)
    return sniff_face_count(p, p.suffix.lower(), size)


def check_file(p: Path, max_file_bytes: int) -> int:
    """The file's size; MeshError when it is missing, a folder, empty or above ``max_file_bytes``."""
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


def sniff_face_count(p: Path, ext: str, size: int) -> int | None:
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


def check_finite(mesh: trimesh.Trimesh, name: str) -> None:
    """MeshError when a vertex is NaN or infinite."""
    v = np.asarray(mesh.vertices)
    if v.size and not np.all(np.isfinite(v)):
        bad = int((~np.isfinite(v)).any(axis=1).sum())
        raise MeshError(f"{name}: {bad} vertices are NaN or infinite")


def scale_mesh(mesh: trimesh.Trimesh, s: np.ndarray) -> trimesh.Trimesh:
    """The mesh with its coordinates scaled by ``s`` per axis (faces flipped for a mirror)."""
    faces = np.asarray(mesh.faces)
    if np.prod(np.sign(s)) < 0:  # a mirror: keep the faces pointing outwards
        faces = faces[:, ::-1]
    return trimesh.Trimesh(vertices=np.asarray(mesh.vertices) * s, faces=faces, process=False)
