"""The built-in offline object set: procedural shapes and pybullet_data objects.

Procedural shapes are made with ``trimesh.creation`` (and a manifold boolean for the L-shape),
centred on the origin, in metres, and written once as OBJ to a cache folder
(``$QDGSET_CACHE/objects/builtin`` or ``~/.cache/qdgset/objects/builtin``); the bytes depend only
on the shape parameters, and a file is replaced atomically, so concurrent workers agree.

pybullet_data objects are read through their URDFs (collision mesh preferred, the URDF ``scale``
applied): the mug (``objects/mug.urdf``: ``mug_col.obj``), the duck (``duck_vhacd.urdf``, scale
0.05) and the 1000 ``random_urdfs/NNN/NNN.urdf`` (scale 0.015). Their URDF masses are placeholders
(the mug's says 1 kg), so entries carry no mass: the density default applies.

Names: every shape in :data:`PROCEDURAL`, ``mug``, ``duck``, ``random_000`` … ``random_999``;
groups ``default`` (:data:`DEFAULT_SET`), ``procedural``, ``pybullet``, ``random_urdfs``; and
shell-style patterns (``random_0*``).
"""

from __future__ import annotations

import fnmatch
import os
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import trimesh

from qdgset.atomic import write_bytes_atomic
from qdgset.errors import ConfigError
from qdgset.objects.entry import ObjectEntry
from qdgset.util import cache_root

#: A quick demo set: three convex shapes that fit the Panda's 8 cm opening and the (concave) mug.
DEFAULT_SET = ("cube_5cm", "cylinder_can", "sphere_6cm", "mug")

_FORMAT_VERSION = 1


def _l_shape() -> trimesh.Trimesh:
    # two 3 cm square bars, 9 cm along x and 7 cm along z, overlapping in a 3 cm cube at the corner
    tr = trimesh.transformations.translation_matrix
    a = trimesh.creation.box(extents=(0.09, 0.03, 0.03), transform=tr((0.03, 0.0, 0.0)))
    b = trimesh.creation.box(extents=(0.03, 0.03, 0.07), transform=tr((0.0, 0.0, 0.02)))
    m = trimesh.boolean.union([a, b], engine="manifold")
    m.apply_translation(-0.5 * (m.bounds[0] + m.bounds[1]))  # bounding-box centre at the origin
    return m


#: name -> (factory, category, description). All sizes in metres.
PROCEDURAL: dict[str, tuple[Callable[[], trimesh.Trimesh], str, str]] = {
    "cube_5cm": (lambda: trimesh.creation.box(extents=(0.05, 0.05, 0.05)), "box", "5 cm cube; fits the 8 cm opening"),
    "box_small": (lambda: trimesh.creation.box(extents=(0.04, 0.06, 0.10)), "box", "4 x 6 x 10 cm box"),
    "box_flat": (lambda: trimesh.creation.box(extents=(0.12, 0.07, 0.025)), "box", "12 x 7 x 2.5 cm book-like box"),
    "box_large": (
        lambda: trimesh.creation.box(extents=(0.072, 0.164, 0.213)),
        "box",
        "cracker-box sized; only the 7.2 cm side fits",
    ),
    "cylinder_can": (
        lambda: trimesh.creation.cylinder(radius=0.033, height=0.10, sections=64),
        "cylinder",
        "soup-can sized cylinder, 6.6 cm x 10 cm",
    ),
    "cylinder_thin": (
        lambda: trimesh.creation.cylinder(radius=0.012, height=0.14, sections=48),
        "cylinder",
        "marker-like thin cylinder, 2.4 cm x 14 cm",
    ),
    "sphere_6cm": (lambda: trimesh.creation.icosphere(subdivisions=3, radius=0.03), "sphere", "6 cm sphere"),
    "capsule": (
        lambda: trimesh.creation.capsule(height=0.08, radius=0.02, count=[32, 32]),
        "capsule",
        "4 cm wide, 12 cm long capsule",
    ),
    "torus": (
        lambda: trimesh.creation.torus(major_radius=0.035, minor_radius=0.012, major_sections=48, minor_sections=24),
        "torus",
        "ring, 9.4 cm across, 2.4 cm thick (not simply connected)",
    ),
    "l_shape": (_l_shape, "l_shape", "L-shaped bar, 3 cm thick (concave)"),
}

#: pybullet_data objects other than the random URDFs: name -> (URDF path in pybullet_data, category).
PYBULLET_OBJECTS = {
    "mug": ("objects/mug.urdf", "mug"),
    "duck": ("duck_vhacd.urdf", "duck"),
}


def default_cache_dir() -> Path:
    """``$QDGSET_CACHE/objects/builtin`` (``~/.cache/qdgset`` when the variable is unset)."""
    return cache_root() / "objects" / "builtin"


def pybullet_data_path() -> Path:
    """The pybullet_data folder; ConfigError when pybullet is not installed."""
    try:
        import pybullet_data
    except ImportError as exc:  # pragma: no cover - pinned dependency
        raise ConfigError("pybullet_data is not installed (pip install pybullet): no pybullet built-in objects") from exc
    return Path(pybullet_data.getDataPath())


def procedural_mesh(name: str) -> trimesh.Trimesh:
    """The procedural shape ``name`` as a fresh mesh (metres, centred on the origin)."""
    if name not in PROCEDURAL:
        raise ConfigError(f"unknown procedural shape {name!r} (known: {', '.join(PROCEDURAL)})")
    m = PROCEDURAL[name][0]()
    return trimesh.Trimesh(np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64), process=False)


def write_procedural(name: str, cache_dir: str | os.PathLike | None = None) -> Path:
    """Write (if absent or different) the procedural shape ``name`` as OBJ in the cache; its path."""
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.obj"
    text = trimesh.exchange.obj.export_obj(
        procedural_mesh(name), include_normals=False, include_color=False, include_texture=False, digits=9
    )
    data = f"# qdgset built-in object {name} (format {_FORMAT_VERSION}), metres\n{text}".encode()
    if path.is_file() and path.read_bytes() == data:
        return path
    write_bytes_atomic(path, data)
    return path


def _random_names(data: Path) -> list[str]:
    d = data / "random_urdfs"
    if not d.is_dir():
        return []
    return sorted(f"random_{s.name}" for s in d.iterdir() if s.is_dir() and (s / f"{s.name}.urdf").is_file())


def builtin_names(include_random: bool = True) -> list[str]:
    """Every built-in object name (procedural first, then pybullet_data)."""
    names = list(PROCEDURAL) + list(PYBULLET_OBJECTS)
    if include_random:
        try:
            names += _random_names(pybullet_data_path())
        except ConfigError:
            pass
    return names


def _expand(names: str | Iterable[str] | None) -> list[str]:
    every = builtin_names()
    if names is None:
        return every
    if isinstance(names, str):
        names = [names]
    groups = {
        "default": list(DEFAULT_SET),
        "procedural": list(PROCEDURAL),
        "pybullet": [n for n in every if n not in PROCEDURAL],
        "random_urdfs": [n for n in every if n.startswith("random_")],
        "all": every,
    }
    out: list[str] = []
    for n in names:
        if n in groups:
            picked = groups[n]
        elif any(c in n for c in "*?["):
            picked = fnmatch.filter(every, n)
            if not picked:
                raise ConfigError(f"no built-in object matches {n!r}")
        elif n in every:
            picked = [n]
        else:
            close = [e for e in every if e.startswith(n[:3])][:8]
            hint = f"; similar: {', '.join(close)}" if close else ""
            raise ConfigError(
                f"unknown built-in object {n!r} (groups: {', '.join(groups)}; shapes: {', '.join(PROCEDURAL)}; "
                f"pybullet: mug, duck, random_000..random_999{hint})"
            )
        out += [p for p in picked if p not in out]
    return out


def builtin_objects(
    names: str | Iterable[str] | None = None, *, cache_dir: str | os.PathLike | None = None
) -> list[ObjectEntry]:
    """Entries for built-in objects: ``names`` (a name, group or pattern, or a list of them; None: all).

    Procedural shapes are written to ``cache_dir`` (default :func:`default_cache_dir`) as needed.
    """
    entries = []
    data: Path | None = None
    for n in _expand(names):
        if n in PROCEDURAL:
            _, cat, desc = PROCEDURAL[n]
            path = write_procedural(n, cache_dir)
            entries.append(ObjectEntry(n, path, "builtin", category=cat, extra={"kind": "procedural", "description": desc}))
            continue
        data = data or pybullet_data_path()
        if n in PYBULLET_OBJECTS:
            rel, cat = PYBULLET_OBJECTS[n]
        else:
            num = n.split("_", 1)[1]
            rel, cat = f"random_urdfs/{num}/{num}.urdf", "random_urdf"
        path = data / rel
        if not path.is_file():
            raise ConfigError(f"{path}: missing from pybullet_data (built-in object {n!r})")
        entries.append(ObjectEntry(n, path, "builtin", category=cat, extra={"kind": "pybullet_data", "urdf": rel}))
    return entries
