"""URDF files as one mesh: every link's collision (or visual) geometry in the root link frame.

:func:`load_urdf_mesh` reads the XML (links, joints at zero, ``origin`` xyz/rpy, mesh ``scale``,
boxes, cylinders, spheres, capsules); :func:`resolve_urdf_path` finds the mesh files it names
(relative, absolute, ``file://``, ``package://``). Mesh files are read by
:func:`qdgset.objects.formats.read_mesh_file`; :func:`qdgset.objects.load.load_object_mesh` reads
a ``.urdf`` through here and then converts, checks and repairs the result like any mesh.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import trimesh

from qdgset.errors import MeshError
from qdgset.objects.formats import (
    DEFAULT_MAX_FACES,
    DEFAULT_MAX_FILE_BYTES,
    check_file,
    check_finite,
    read_mesh_file,
    scale_mesh,
)
from qdgset.objects.repair import geometry_only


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
    check_file(p, max_file_bytes)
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
        check_finite(m, str(file))
        s = _floats(mesh_el.get("scale"), 3, [1, 1, 1], f"{p}: mesh scale of {fname}")
        if np.any(s == 0):
            raise MeshError(f"{p}: mesh scale of {fname} has a zero")
        if not np.allclose(s, 1.0):
            m = scale_mesh(m, s)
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
