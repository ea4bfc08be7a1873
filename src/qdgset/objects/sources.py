"""Enumerate objects from the on-disk layouts of the public object sets, a plain folder, or the
built-in offline set.

Every adapter yields :class:`ObjectEntry` records (name, mesh path, source, optional mass in kg,
category, the units the file is in) in a deterministic (sorted) order, without loading any mesh.
Users download the sets themselves; the layouts recognised are:

==============  ===============================================================================
``ycb``         ``<root>/<id_name>/google_16k/textured.obj`` (also ``nontextured.ply|stl``; then
                ``google_64k``, ``google_512k``, ``tsdf``, ``poisson``), or flat ``<root>/<id>.stl``
``kit``         ``<root>/[<Name>/]<Name>_25k_tex.obj`` (resolutions 25k, 5k, 800, Orig; ``_tex``
                optional), or VRML ``<Name>.wrl``; millimetre files are converted by ``units="auto"``
``3dnet``       ``<root>/<category>/<model>.ply``, or ``<root>/Cat10_ModelDatabase/<category>/...``
``egad``        ``<root>/egad_train_set/**.obj`` and ``<root>/egad_eval_set/**.obj`` (millimetres)
``shapenetcore`` ``<root>/<synset>/<model_id>/models/model_normalized.obj`` (v2) or ``.../model.obj``
                (v1); ``taxonomy.json`` names the categories. Sizes are normalised: rescale them
``shapenetsem`` ``<root>/models-OBJ/models/<id>.obj`` with ``<root>/metadata.csv``: ``unit`` (model units
                to metres) becomes the entry's ``scale``, ``weight`` (kg) its mass, and the
                ``up``/``front`` axes are turned to +z/-y (ShapeNetSem's default alignment)
``graspnet``    ``<root>/models/<NNN>/nontextured.ply`` (GraspNet-1Billion; else ``textured.obj``)
``folder``      any supported mesh or URDF below ``<root>`` (meshes a URDF there names are skipped)
``builtin``     procedural shapes and pybullet_data objects (:mod:`qdgset.objects.builtin`)
==============  ===============================================================================

Masses: ``iter_source(..., masses=TABLE)`` with a dict ``{name: kg}`` or a JSON file; without it a
``masses.json`` (``{name: kg}``) or an ``objects.json`` (``{"objects": {name: {"mass_kg": kg}}}``) in
the root is used when present.

One job, a little over 450 lines: one short adapter per layout in the table above, sharing the
folder walks and mass tables; they stay in one module so that every recognised layout reads in one
place.
"""

from __future__ import annotations

import csv
import inspect
import json
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import replace
from pathlib import Path

from qdgset.errors import ConfigError, MeshError
from qdgset.objects.builtin import builtin_objects
from qdgset.objects.entry import ObjectEntry
from qdgset.objects.formats import SUPPORTED_FORMATS
from qdgset.objects.urdf import resolve_urdf_path


# ----------------------------------------------------------------------------------------------
# helpers

_MESH_EXTS = tuple(e for e in SUPPORTED_FORMATS if e != ".urdf")
_SAFE = re.compile(r"[^A-Za-z0-9_.+-]+")


def entry_name(text: str) -> str:
    """An entry name from a file path: every run of characters other than letters, digits, ``_.+-``
    replaced by ``_``."""
    return _SAFE.sub("_", text).strip("_") or "object"


def _visible(p: Path, root: Path) -> bool:
    return not any(part.startswith(".") for part in p.relative_to(root).parts)


def _rglob(root: Path, exts: Iterable[str]) -> list[Path]:
    exts = tuple(e.lower() for e in exts)
    out = [p for p in root.rglob("*") if p.is_file() and p.suffix.lower() in exts and _visible(p, root)]
    return sorted(out)


def _subdirs(root: Path) -> list[Path]:
    return sorted(d for d in root.iterdir() if d.is_dir() and not d.name.startswith("."))


def mass_table(root: Path | None, masses) -> dict[str, float]:
    """``{name: kg}`` from ``masses`` (a dict or a JSON file), else from ``masses.json`` or
    ``objects.json`` in ``root`` (see the module docstring); empty where there is none."""
    if masses is None:
        if root is None:
            return {}
        for cand in ("masses.json", "objects.json"):
            if (root / cand).is_file():
                masses = root / cand
                break
        else:
            return {}
    if isinstance(masses, (str, os.PathLike)):
        mp = Path(masses)
        try:
            data = json.loads(mp.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(f"{mp}: cannot read the mass table ({exc})") from exc
    elif isinstance(masses, Mapping):
        data = masses
    else:
        raise ConfigError(f"masses must be a dict {{name: kg}} or a JSON file, not {type(masses).__name__}")
    if isinstance(data, Mapping) and isinstance(data.get("objects"), Mapping):
        data = data["objects"]
    table: dict[str, float] = {}
    for name, val in dict(data).items():
        if isinstance(val, Mapping):
            val = val.get("mass_kg", val.get("mass"))
        try:
            kg = float(val)
        except (TypeError, ValueError):
            continue
        if kg > 0:
            table[str(name)] = kg
    return table


# ----------------------------------------------------------------------------------------------
# adapters

YCB_VARIANTS = ("google_16k", "google_64k", "google_512k", "tsdf", "poisson")
YCB_FILES = ("textured.obj", "nontextured.ply", "nontextured.stl")


def iter_ycb(root: Path, *, variant: str | Iterable[str] | None = None, units: str = "m") -> Iterator[ObjectEntry]:
    """YCB: ``<id_name>/<variant>/<file>`` folders (first variant of ``variant`` present) and flat mesh files."""
    variants = YCB_VARIANTS if variant is None else ((variant,) if isinstance(variant, str) else tuple(variant))
    for d in _subdirs(root):
        found = None
        for v in variants:
            for fname in YCB_FILES:
                if (d / v / fname).is_file():
                    found = (v, d / v / fname)
                    break
            if found:
                break
        if found:
            yield ObjectEntry(d.name, found[1], "ycb", units=units, extra={"variant": found[0]})
    for f in sorted(f for f in root.iterdir() if f.is_file() and f.suffix.lower() in _MESH_EXTS):
        yield ObjectEntry(f.stem, f, "ycb", units=units, extra={"variant": "flat"})


KIT_RESOLUTIONS = ("25k", "5k", "800", "Orig")
_KIT_RE = re.compile(r"^(?P<name>.+?)_(?P<res>800|5k|25k|orig)(?P<tex>_tex)?$", re.I)


def iter_kit(root: Path, *, resolution: str = "25k", units: str = "auto") -> Iterator[ObjectEntry]:
    """KIT ObjectModels: ``<Name>_<res>[_tex].obj`` files anywhere below ``root``, one per name.

    The ``resolution`` asked for is preferred, then 25k, 5k, 800, Orig. KIT files are in millimetres;
    ``units="auto"`` converts them (and leaves files already in metres alone).
    """
    if resolution.lower() not in [r.lower() for r in KIT_RESOLUTIONS]:
        raise ConfigError(f"KIT resolution must be one of {', '.join(KIT_RESOLUTIONS)}, not {resolution!r}")
    order = [resolution.lower()] + [r.lower() for r in KIT_RESOLUTIONS if r.lower() != resolution.lower()]
    best: dict[str, tuple[tuple[int, int], Path, str]] = {}
    for f in _rglob(root, _MESH_EXTS):
        m = _KIT_RE.match(f.stem)
        if m:
            res, name = m["res"].lower(), m["name"]
        elif f.suffix.lower() == ".wrl":  # KIT's VRML models: <Name>.wrl, the original resolution
            res, name = "orig", f.stem
        else:
            continue
        rank = (order.index(res), {".obj": 0, ".wrl": 2}.get(f.suffix.lower(), 1))
        if name not in best or rank < best[name][0]:
            best[name] = (rank, f, res)
    for name in sorted(best):
        _, f, res = best[name]
        yield ObjectEntry(name, f, "kit", units=units, extra={"resolution": res})


def iter_3dnet(root: Path, *, units: str = "auto") -> Iterator[ObjectEntry]:
    """3DNet: ``<category>/<model>.ply`` under ``root``, or under each ``Cat*_ModelDatabase`` in it."""
    dbs = [d for d in _subdirs(root) if re.match(r"(?i)cat\d+_modeldatabase$", d.name)]
    multi = len(dbs) > 1
    for db in dbs or [root]:
        for cat in _subdirs(db):
            for f in sorted(cat.glob("*.ply")):
                name = f"{cat.name}_{f.stem}"
                if multi:
                    name = f"{db.name.split('_')[0]}_{name}"
                yield ObjectEntry(entry_name(name), f, "3dnet", category=cat.name, units=units, extra={"database": db.name})


EGAD_SETS = {"train": "egad_train_set", "eval": "egad_eval_set"}
_EGAD_RE = re.compile(r"^(?P<letter>[A-Z])(?P<number>\d+)")


def iter_egad(root: Path, *, split: str = "both", units: str = "auto") -> Iterator[ObjectEntry]:
    """EGAD: ``egad_train_set`` and/or ``egad_eval_set`` (``split``: train, eval, both) OBJ files.

    EGAD meshes are in millimetres (made for 3D printing); ``units="auto"`` converts them. The
    file name's letter (grasp difficulty) and number (shape complexity) are recorded in ``extra``.
    """
    if split not in ("train", "eval", "both"):
        raise ConfigError(f"EGAD split must be train, eval or both, not {split!r}")
    wanted = ["train", "eval"] if split == "both" else [split]
    dirs = []
    for s in wanted:
        if root.name == EGAD_SETS[s]:
            dirs.append((s, root))
        elif (root / EGAD_SETS[s]).is_dir():
            dirs.append((s, root / EGAD_SETS[s]))
    if not dirs:
        raise ConfigError(f"{root}: no {' or '.join(EGAD_SETS[s] for s in wanted)} folder (EGAD layout)")
    for s, d in dirs:
        for f in _rglob(d, (".obj",)):
            extra = {"split": s}
            m = _EGAD_RE.match(f.stem)
            if m:
                extra.update(difficulty=m["letter"], complexity=int(m["number"]))
            yield ObjectEntry(entry_name(f"{s}_{f.stem}"), f, "egad", category=s, units=units, extra=extra)


def iter_shapenetcore(root: Path, *, synsets: Iterable[str] | None = None, units: str = "m") -> Iterator[ObjectEntry]:
    """ShapeNetCore v2 (``models/model_normalized.obj``) or v1 (``model.obj``) per synset and model.

    ShapeNetCore models are normalised (unit bounding-box diagonal): rescale them
    (:mod:`qdgset.objects.rescale`) before use.
    """
    names: dict[str, str] = {}
    tax = root / "taxonomy.json"
    if tax.is_file():
        try:
            for item in json.loads(tax.read_text(encoding="utf-8")):
                names[str(item.get("synsetId"))] = str(item.get("name", "")).split(",")[0].strip()
        except (OSError, json.JSONDecodeError, AttributeError, TypeError):
            names = {}
    keep = None if synsets is None else {str(s) for s in synsets}
    for syn in _subdirs(root):
        if not re.fullmatch(r"\d{8}", syn.name) or (keep is not None and syn.name not in keep):
            continue
        for model in _subdirs(syn):
            for rel, version in (("models/model_normalized.obj", 2), ("model.obj", 1)):
                f = model / rel
                if f.is_file():
                    yield ObjectEntry(
                        f"{syn.name}_{model.name}",
                        f,
                        "shapenetcore",
                        category=names.get(syn.name) or syn.name,
                        units=units,
                        extra={"synset": syn.name, "model_id": model.name, "version": version, "normalized": True},
                    )
                    break


def iter_shapenetsem(
    root: Path, *, categories: Iterable[str] | None = None, require_metadata: bool = False, align: bool = True
) -> Iterator[ObjectEntry]:
    """ShapeNetSem: ``models-OBJ/models/<id>.obj`` with ``metadata.csv`` (``fullId`` = ``wss.<id>``).

    ``unit`` (the factor from model units to metres) becomes ``scale``; ``weight`` (kg) the mass;
    the first of ``category`` the category. Models without a unit are read with ``units="auto"``;
    ``require_metadata`` skips models absent from the metadata. With ``align`` (default) each model
    is turned so that its ``up`` axis is +z and its ``front`` axis -y (:func:`alignment_rotation`).
    """
    models = next((d for d in (root / "models-OBJ" / "models", root / "models", root) if d.is_dir() and any(d.glob("*.obj"))), None)
    if models is None:
        raise ConfigError(f"{root}: no models-OBJ/models/*.obj (ShapeNetSem layout)")
    meta: dict[str, dict] = {}
    for cand in (root / "metadata.csv", models.parent / "metadata.csv", models.parent.parent / "metadata.csv"):
        if cand.is_file():
            with open(cand, newline="", encoding="utf-8", errors="replace") as fh:
                for row in csv.DictReader(fh):
                    fid = (row.get("fullId") or "").strip()
                    meta[fid.split(".", 1)[1] if "." in fid else fid] = row
            break
    keep = None if categories is None else {c.lower() for c in categories}
    for f in sorted(models.glob("*.obj")):
        row = meta.get(f.stem)
        if row is None and require_metadata:
            continue
        cats = [c.strip() for c in (row.get("category") or "").split(",") if c.strip()] if row else []
        if keep is not None and not keep.intersection(c.lower() for c in cats):
            continue
        unit = _positive(row.get("unit")) if row else None
        weight = _positive(row.get("weight")) if row else None
        extra = {"id": f.stem}
        if row:
            extra.update({k: row[k] for k in ("up", "front", "aligned.dims", "name") if row.get(k)})
        rotation = None
        if align and row:
            rotation = alignment_rotation(row.get("up"), row.get("front"))
            if rotation is not None:
                extra["aligned"] = True
        yield ObjectEntry(
            f.stem,
            f,
            "shapenetsem",
            mass=weight,
            category=cats[0] if cats else None,
            units="m" if unit else "auto",
            scale=unit or 1.0,
            extra=extra,
            rotation=rotation,
        )


#: ShapeNetSem's canonical axes: models whose metadata gives no ``up``/``front`` use these.
SHAPENETSEM_UP = (0.0, 0.0, 1.0)
SHAPENETSEM_FRONT = (0.0, -1.0, 0.0)


def _axis(text) -> "list[float] | None":
    if not text:
        return None
    parts = [t for t in re.split(r"[\s,\\]+", str(text).strip()) if t]
    try:
        v = [float(t) for t in parts]
    except ValueError:
        return None
    return v if len(v) == 3 and any(v) else None


def alignment_rotation(up, front) -> "list[list[float]] | None":
    """The rotation taking a model's ``up`` axis to +z and its ``front`` axis to -y (ShapeNetSem's
    metadata writes them as ``0\\,0\\,1``); None when both are absent or already canonical, or
    when they are parallel."""
    import numpy as np

    u, fr = _axis(up), _axis(front)
    if u is None and fr is None:
        return None
    u = np.asarray(u if u is not None else SHAPENETSEM_UP, dtype=float)
    fr = np.asarray(fr if fr is not None else SHAPENETSEM_FRONT, dtype=float)
    u /= np.linalg.norm(u)
    fr = fr - u * float(fr @ u)
    if np.linalg.norm(fr) < 1e-6:
        return None
    fr /= np.linalg.norm(fr)
    src = np.stack([np.cross(fr, u), fr, u])  # rows: the model's right, front, up
    cu, cf = np.asarray(SHAPENETSEM_UP), np.asarray(SHAPENETSEM_FRONT)
    dst = np.stack([np.cross(cf, cu), cf, cu])
    R = dst.T @ src  # R @ up = +z, R @ front = -y
    if np.allclose(R, np.eye(3)):
        return None
    return R.tolist()


def _positive(text) -> float | None:
    try:
        v = float(text)
    except (TypeError, ValueError):
        return None
    return v if v > 0 and v == v and v != float("inf") else None


GRASPNET_FILES = ("nontextured.ply", "textured.obj", "nontextured_simplified.ply")


def iter_graspnet(root: Path, *, units: str = "m") -> Iterator[ObjectEntry]:
    """GraspNet-1Billion: ``models/<NNN>/nontextured.ply`` (``root`` may be the ``models`` folder)."""
    models = root / "models" if (root / "models").is_dir() else root
    for d in _subdirs(models):
        if not d.name.isdigit():
            continue
        for fname in GRASPNET_FILES:
            if (d / fname).is_file():
                yield ObjectEntry(d.name, d / fname, "graspnet", units=units, extra={"file": fname})
                break


def iter_folder(root: Path, *, recursive: bool = True, units: str = "m") -> Iterator[ObjectEntry]:
    """Every supported mesh file and URDF in ``root`` (and below, with ``recursive``).

    Names are the path relative to ``root`` without extension, ``/`` replaced by ``__``; a mesh that
    a URDF in the folder references is left to that URDF.
    """
    exts = tuple(SUPPORTED_FORMATS)
    files = _rglob(root, exts) if recursive else sorted(f for f in root.iterdir() if f.is_file() and f.suffix.lower() in exts)
    referenced: set[Path] = set()
    for f in files:
        if f.suffix.lower() == ".urdf":
            referenced |= _urdf_mesh_files(f)
    seen: dict[str, int] = {}
    for f in files:
        if f.resolve() in referenced:
            continue
        name = entry_name(f.relative_to(root).with_suffix("").as_posix().replace("/", "__"))
        if name in seen:
            seen[name] += 1
            name = f"{name}_{f.suffix.lower().lstrip('.')}"
        else:
            seen[name] = 1
        yield ObjectEntry(name, f, "folder", units=units)


def _urdf_mesh_files(urdf: Path) -> set[Path]:

    out: set[Path] = set()
    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError):
        return out
    for m in root.iter("mesh"):
        fn = m.get("filename")
        if fn:
            try:
                out.add(resolve_urdf_path(fn, urdf).resolve())
            except MeshError:
                pass
    return out


def _iter_builtin(root: Path | None = None, *, names=None, cache_dir=None) -> Iterator[ObjectEntry]:

    yield from builtin_objects(names, cache_dir=cache_dir if cache_dir is not None else root)


#: Source kinds and their adapters.
SOURCES = {
    "ycb": iter_ycb,
    "kit": iter_kit,
    "3dnet": iter_3dnet,
    "egad": iter_egad,
    "shapenetcore": iter_shapenetcore,
    "shapenetsem": iter_shapenetsem,
    "graspnet": iter_graspnet,
    "folder": iter_folder,
    "builtin": _iter_builtin,
}
ALIASES = {
    "shapenet": "shapenetcore",
    "graspnet1b": "graspnet",
    "graspnet-1billion": "graspnet",
    "dir": "folder",
    "directory": "folder",
    "3d-net": "3dnet",
}


def source_kinds() -> list[str]:
    """The source kinds :func:`iter_source` knows (aliases excluded)."""
    return list(SOURCES)


def iter_source(kind: str, root: str | os.PathLike | None = None, *, masses=None, **opts) -> Iterator[ObjectEntry]:
    """Enumerate the objects of a source of ``kind`` (see :data:`SOURCES`) laid out under ``root``.

    ``opts`` are the adapter's options (e.g. ``variant`` for YCB, ``split`` for EGAD, ``names`` for
    builtin). ``masses`` is a ``{name: kg}`` dict or JSON file filling in masses the source lacks.
    Raises ConfigError for an unknown kind or option, or a missing root.
    """
    key = ALIASES.get(str(kind).lower(), str(kind).lower())
    if key not in SOURCES:
        raise ConfigError(f"unknown object source {kind!r} (known: {', '.join(SOURCES)})")
    fn = SOURCES[key]
    params = [p for p in inspect.signature(fn).parameters.values() if p.kind == p.KEYWORD_ONLY]
    allowed = {p.name for p in params}
    bad = sorted(set(opts) - allowed)
    if bad:
        raise ConfigError(
            f"unknown option{'s' if len(bad) > 1 else ''} {', '.join(bad)} for source {key!r} "
            f"(options: {', '.join(sorted(allowed)) or 'none'})"
        )
    rp: Path | None = None
    if key != "builtin" or root is not None:
        if root is None:
            raise ConfigError(f"source {key!r} needs a root folder")
        rp = Path(root).expanduser()
        if not rp.is_dir() and key != "builtin":
            raise ConfigError(f"{rp}: source root folder does not exist (source {key!r})")
    table = mass_table(rp if key != "builtin" else None, masses)
    for entry in fn(rp, **opts):
        if entry.mass is None and entry.name in table:
            entry = replace(entry, mass=table[entry.name])
        yield entry
