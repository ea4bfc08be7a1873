"""The benchmarks' objects: the project's YCB scans with their masses, pybullet_data's mug, built-ins.

The YCB folder is ``$QDGSET_SHARED/objects/ycb`` (default: the ``shared`` folder beside the
repository): flat ``<key>.stl`` scans with masses in ``objects.json`` (``{"objects": {key:
{"mass_kg": ...}}}``). Where it is absent the YCB objects are skipped with a message, never an
error, so a benchmark still runs on the objects every install has.

- :func:`ycb_dir`, :func:`ycb_masses`: the folder and its masses;
- :func:`ycb_objects`: ``(name, path, mass)`` of the available YCB objects among ``names``;
- :func:`resolve_objects`: a ``--objects`` list (YCB names, ``pybullet_mug``, the benchmark's own
  built-ins, ``PATH[@MASS_KG]``) as ``(name, mesh, mass)``;
- :func:`acronym_dir`, :func:`acronym_object`, :data:`ACRONYM_OBJECTS`: objects of an ACRONYM
  folder (``$QDGSET_ACRONYM`` or ``shared/acronym``), their meshes scaled to metres;
- :func:`bench_objects`: :func:`resolve_objects` plus the groups ``ycb``, ``builtin`` (the built-in
  default set), ``builtin:NAME``, ``acronym`` (:data:`ACRONYM_OBJECTS`) and ``acronym:PREFIX``.

Imports of meshes and files are made inside the functions that need them: ``qdgset`` imports every
``qdgset.bench`` module (this one with them) when it builds its parser, and trimesh and h5py would
add seconds to ``qdgset --help``. pybullet (for pybullet_data's mug) is an optional extra.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from qdgset.errors import ConfigError

#: Benchmark object names of the YCB scans → file key in the YCB folder.
YCB_KEYS = {
    "ycb_mug": "025_mug",
    "ycb_tennis_ball": "056_tennis_ball",
    "ycb_cracker_box": "003_cracker_box",
    "ycb_bowl": "024_bowl",
    "ycb_rubiks_cube": "077_rubiks_cube",
}
#: ACRONYM objects of the benchmarks (file-name prefixes): a bottle, a bowl, a knife, two mugs, scissors.
ACRONYM_OBJECTS = (
    "Bottle_3dbd66422997d234b811ffed11682339",
    "Bowl_75467099fb4d6984df85db41e3677c28_0.0087517",
    "Knife_5aaec976445f88662b994aa4e028ede1_0.0140175",
    "Mug_5b0c679eb8a2156c4314179664d18101",
    "Mug_24651c3767aa5089e19f4cee87249aca_0.000274333",
    "Scissors_7269bfabad0e849fae2e418ba2a26fc3",
)
#: pybullet_data's mug and the mass the benchmarks give it (kg).
PYBULLET_MUG_MASS = 0.1


def shared_dir() -> Path:
    """``$QDGSET_SHARED``, or the ``shared`` folder beside the repository."""
    env = os.environ.get("QDGSET_SHARED")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[3].parent / "shared"


def ycb_dir() -> Path:
    return shared_dir() / "objects" / "ycb"


def ycb_masses(folder: str | os.PathLike | None = None) -> dict[str, float]:
    """``{key: mass_kg}`` from the YCB folder's ``objects.json``; empty where there is none."""
    from qdgset.objects.sources import mass_table  # lazy: see the module docstring

    f = Path(folder if folder is not None else ycb_dir()) / "objects.json"
    return mass_table(None, f) if f.exists() else {}


def ycb_objects(names: Iterable[str], *, log: Callable[[str], Any] = print) -> list[tuple[str, str, float]]:
    """``(name, mesh path, mass)`` of each YCB object of ``names`` (keys of :data:`YCB_KEYS`) that
    the YCB folder holds, in order; logs a line for each one it skips. Other names are ignored."""
    ycb = ycb_dir()
    masses = ycb_masses(ycb)
    out = []
    for name in names:
        key = YCB_KEYS.get(name)
        if key is None:
            continue
        if key not in masses or not (ycb / f"{key}.stl").exists():
            log(f"skipping {name}: YCB objects not found at {ycb} (set QDGSET_SHARED)")
            continue
        out.append((name, str(ycb / f"{key}.stl"), masses[key]))
    return out


def pybullet_mug_path() -> str | None:
    """pybullet_data's ``mug.obj``, or None where pybullet is not installed."""
    try:
        import pybullet_data
    except ImportError:
        return None
    return str(Path(pybullet_data.getDataPath()) / "objects" / "mug.obj")


def resolve_objects(
    names: Iterable[str],
    *,
    builtin: Callable[[str], tuple[Any, float | None] | None] = lambda name: None,
    unknown_mass: float | None = None,
    log: Callable[[str], Any] = print,
) -> list[tuple[str, Any, float | None]]:
    """``(name, mesh, mass)`` for each available object of a ``--objects`` list, in order.

    A name is a YCB object (:data:`YCB_KEYS`; skipped with a message where the folder lacks it),
    ``pybullet_mug`` (skipped where pybullet is not installed), a name ``builtin(name)`` knows
    (it returns ``(mesh, mass)``, or None for a name it does not know), or ``PATH[@MASS_KG]``
    (named after the file; ``unknown_mass`` without ``@MASS_KG``). Anything else is a ConfigError.
    """
    names = list(names)
    ycb = {n: (n, p, m) for n, p, m in ycb_objects([n for n in names if n in YCB_KEYS], log=log)}
    out: list[tuple[str, Any, float | None]] = []
    for name in names:
        if name in YCB_KEYS:
            if name in ycb:
                out.append(ycb[name])
            continue
        if name == "pybullet_mug":
            path = pybullet_mug_path()
            if path is None:
                log("skipping pybullet_mug: pybullet is not installed")
                continue
            out.append((name, path, PYBULLET_MUG_MASS))
            continue
        known = builtin(name)
        if known is not None:
            out.append((name, *known))
            continue
        path, _, mass = name.partition("@")
        if not Path(path).exists():
            raise ConfigError(f"--objects: {name!r} is neither a known object nor an existing mesh path")
        out.append((Path(path).stem, path, float(mass) if mass else unknown_mass))
    return out


def acronym_dir() -> Path:
    """``$QDGSET_ACRONYM``, or ``shared/acronym`` beside the repository."""
    env = os.environ.get("QDGSET_ACRONYM")
    return Path(env) if env else shared_dir() / "acronym"


def acronym_mesh(grasps, root: str | os.PathLike) -> Any:
    """The mesh an ACRONYM grasp file (:func:`qdgset.dataset.acronym.read_acronym_file`) refers to,
    under the mesh root ``root``, scaled by its ``object/scale`` to metres (the grasps' frame)."""
    import trimesh

    from qdgset.dataset.acronym import resolve_acronym_mesh  # lazy: see the module docstring

    mesh = trimesh.load(str(resolve_acronym_mesh(grasps, Path(root))), force="mesh", process=True)
    mesh.apply_scale(grasps.scale)
    return mesh


def acronym_object(prefix: str, root: str | os.PathLike | None = None) -> tuple[str, Any, float]:
    """(short name, trimesh scaled to metres, mass; NaN where the file has none) of the first grasp
    file under ``root/grasps`` whose name starts with ``prefix``."""
    import math

    from qdgset.dataset.acronym import read_acronym_file  # lazy: see the module docstring

    root = Path(root) if root is not None else acronym_dir()
    files = sorted((root / "grasps").glob(f"{prefix}*.h5"))
    if not files:
        raise ConfigError(f"--objects acronym:{prefix}: no grasp file {root / 'grasps'}/{prefix}*.h5")
    a = read_acronym_file(files[0])
    mesh = acronym_mesh(a, root)
    category, ident = files[0].stem.split("_")[:2]
    return f"{category}_{ident[:6]}", mesh, float(a.mass) if math.isfinite(a.mass) else float("nan")


def bench_objects(
    names: Iterable[str],
    *,
    acronym: str | os.PathLike | None = None,
    builtin: Callable[[str], tuple[Any, float | None] | None] = lambda name: None,
    log: Callable[[str], Any] = print,
) -> list[tuple[str, Any, float]]:
    """``(name, mesh, mass)`` of every object of a ``--objects`` list with groups (see the module
    docstring), in order and without repeats; a missing YCB or ACRONYM folder skips its objects
    with a message. Masses are NaN where unknown (the density default applies)."""
    root = Path(acronym) if acronym else acronym_dir()
    out: list[tuple[str, Any, float]] = []
    for name in names:
        if name == "ycb":
            out += resolve_objects(list(YCB_KEYS), log=log)
        elif name == "builtin" or name.startswith("builtin:"):
            from qdgset.objects.builtin import DEFAULT_SET, builtin_objects  # lazy: see the module docstring

            for e in builtin_objects(list(DEFAULT_SET) if name == "builtin" else name.split(":", 1)[1]):
                out.append((f"builtin_{e.name}", str(e.path), float("nan")))
        elif name == "acronym" or name.startswith("acronym:"):
            if not (root / "grasps").is_dir():
                log(f"skipping {name}: no ACRONYM folder at {root} (pass --acronym DIR)")
                continue
            for prefix in ACRONYM_OBJECTS if name == "acronym" else [name.split(":", 1)[1]]:
                out.append(acronym_object(prefix, root))
        else:
            out += resolve_objects([name], builtin=builtin, unknown_mass=float("nan"), log=log)
    return list({o[0]: o for o in out}.values())
