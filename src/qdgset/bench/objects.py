"""The benchmarks' objects: the project's YCB scans with their masses, pybullet_data's mug, built-ins.

The YCB folder is ``$QDGSET_SHARED/objects/ycb`` (default: the ``shared`` folder beside the
repository): flat ``<key>.stl`` scans with masses in ``objects.json`` (``{"objects": {key:
{"mass_kg": ...}}}``). Where it is absent the YCB objects are skipped with a message, never an
error, so a benchmark still runs on the objects every install has.

- :func:`ycb_dir`, :func:`ycb_masses`: the folder and its masses;
- :func:`ycb_objects`: ``(name, path, mass)`` of the available YCB objects among ``names``;
- :func:`resolve_objects`: a ``--objects`` list (YCB names, ``pybullet_mug``, the benchmark's own
  built-ins, ``PATH[@MASS_KG]``) as ``(name, mesh, mass)``.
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
    from qdgset.objects.sources import mass_table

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
