"""A small reader for the triangle meshes of VRML files (``.wrl``, VRML 1.0 and 2.0/97), which trimesh
does not read; KIT's object models ship in this format.

What is read: every ``IndexedFaceSet`` (VRML 2.0) or ``Coordinate3`` + ``IndexedFaceSet`` pair
(VRML 1.0): the ``point [...]`` list of its coordinates and its ``coordIndex [...]`` polygons
(``-1`` ends a polygon; polygons are split into triangle fans). Several shapes are merged into one
mesh. ``Transform``/``Separator`` nodes are not applied (object scans are stored as one shape in
the object frame); colours, normals and textures are ignored. Gzip-compressed files (``.wrl`` or
``.wrl.gz``) are decompressed. Anything else is a :class:`qdgset.errors.MeshError`.
"""

from __future__ import annotations

import gzip
import os
import re
from pathlib import Path

import numpy as np

from qdgset.errors import MeshError

_COMMENT = re.compile(r"#[^\n\r]*")
_LIST = r"\[([^\]]*)\]"
_POINT = re.compile(r"\bpoint\s*" + _LIST)
_INDEX = re.compile(r"\bcoordIndex\s*" + _LIST)
_SEP = re.compile(r"[\s,]+")


def read_vrml_text(path: str | os.PathLike) -> str:
    p = Path(path)
    raw = p.read_bytes()
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as exc:
            raise MeshError(f"{p}: corrupt gzip-compressed VRML file ({exc})") from exc
    if not raw.lstrip().startswith(b"#VRML"):
        raise MeshError(f"{p}: not a VRML file (no '#VRML' header)")
    return raw.decode("utf-8", errors="replace")


def _numbers(text: str, kind: type, p: Path, what: str) -> np.ndarray:
    items = [t for t in _SEP.split(text.strip()) if t]
    try:
        return np.array([kind(float(t)) if kind is int else float(t) for t in items], dtype=np.float64 if kind is float else np.int64)
    except ValueError as exc:
        raise MeshError(f"{p}: unreadable {what} in a VRML IndexedFaceSet ({exc})") from exc


def parse_vrml(text: str, name: str = "VRML") -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V,3), triangles (F,3)) of every indexed face set in VRML ``text``."""
    p = Path(name)
    body = _COMMENT.sub("", text)
    events = sorted([(m.start(), "point", m.group(1)) for m in _POINT.finditer(body)]
                    + [(m.start(), "index", m.group(1)) for m in _INDEX.finditer(body)])
    verts: list[np.ndarray] = []
    tris: list[np.ndarray] = []
    current: np.ndarray | None = None
    offset = 0
    n_total = 0
    for _pos, kind, content in events:
        if kind == "point":
            pts = _numbers(content, float, p, "point list")
            if pts.size % 3:
                raise MeshError(f"{p}: a VRML point list holds {pts.size} numbers, not a multiple of 3")
            current = pts.reshape(-1, 3)
            verts.append(current)
            offset = n_total
            n_total += len(current)
            continue
        if current is None:
            raise MeshError(f"{p}: a VRML coordIndex comes before any point list")
        idx = _numbers(content, int, p, "coordIndex")
        poly: list[int] = []
        for i in list(idx) + [-1]:
            if i >= 0:
                poly.append(int(i))
                continue
            if len(poly) >= 3:
                a = poly[0]
                tris.extend(np.array([[a, poly[j], poly[j + 1]] for j in range(1, len(poly) - 1)]) + offset)
            poly = []
        if len(idx) and (idx.max() >= len(current)):
            raise MeshError(f"{p}: a VRML coordIndex refers to point {int(idx.max())} of {len(current)}")
    if not verts or not tris:
        raise MeshError(f"{p}: no IndexedFaceSet with faces in this VRML file")
    return np.concatenate(verts), np.asarray(tris, dtype=np.int64).reshape(-1, 3)


def load_vrml(path: str | os.PathLike):
    """The ``.wrl`` file ``path`` as one ``trimesh.Trimesh`` (file units, not processed)."""
    import trimesh

    v, f = parse_vrml(read_vrml_text(path), str(path))
    if not np.isfinite(v).all():
        raise MeshError(f"{path}: non-finite coordinates in the VRML file")
    return trimesh.Trimesh(v, f, process=False)
