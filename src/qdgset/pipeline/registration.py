"""Objects of a generation run: enumerate the sources, prepare each mesh into the dataset folder.

Preparing a source object (:func:`prepare_entry`, run by the executor's workers):

1. load, check and repair it in metres (:func:`qdgset.objects.sources.ObjectEntry.load`);
2. downsample it below 300 kB (binary STL size) when larger (:func:`qdgset.objects.simplify.simplify_to_size`);
3. write it as ``meshes/<name>.obj`` (deterministic bytes, atomic), the frame every grasp refers to;
4. write its K augmentations ``meshes/<name>_augNNN.obj``: augmentation k scales the mesh *as
   stored* by ``D = diag(a)`` about its bounding-box centre, ``a`` drawn from
   ``(seed, object name, k)`` (:func:`qdgset.objects.augment.augment_mesh`).

It returns the catalog rows to add; the driver adds them (core and augmentations in one
transaction). A mesh that cannot be used gives an error string instead, recorded as a failed object.
"""

from __future__ import annotations

import os
import traceback
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.atomic import write_bytes_atomic
from qdgset.dataset.schema import safe_name
from qdgset.errors import ConfigError, QdgsetError
from qdgset.objects.augment import augment_mesh
from qdgset.objects.load import load_object_mesh
from qdgset.objects.rescale import entry_sizes, rescale_to_reference
from qdgset.objects.simplify import simplify_to_size
from qdgset.objects.sources import ObjectEntry, iter_source, mass_table
from qdgset.pipeline.config import GenerateConfig
from qdgset.pipeline.objecttask import TaskSettings
from qdgset.pipeline.searching import check_method
from qdgset.pipeline.seeds import object_seed

MESHES_DIR = "meshes"
GRASPS_DIR = "grasps"


def augmentation_name(core: str, index: int) -> str:
    """``<core>_augNNN`` (as ``qdgset augment`` names its files)."""
    return f"{core}_aug{int(index):03d}"


def enumerate_objects(cfg: GenerateConfig) -> list[Any]:
    """Every source entry of the config (sorted within a source, sources in order), limits applied.

    Names are made file-safe; a name given by several sources is prefixed by its source
    (``ycb-025_mug``). ConfigError for an unreadable source.
    """

    global_masses = mass_table(None, cfg.masses) if cfg.masses is not None else {}
    entries = []
    for index, spec in enumerate(cfg.sources):
        got = []
        for e in iter_source(spec.kind, spec.root, masses=spec.masses, **spec.options):
            if e.mass is None and e.name in global_masses:
                e = replace(e, mass=global_masses[e.name])
            e = replace(e, extra={**e.extra, "source_index": index,
                                  **({"gripper": spec.gripper} if spec.gripper else {})})
            got.append(e)
            if spec.limit and len(got) >= spec.limit:
                break
        entries.extend(got)
    counts: dict[str, int] = {}
    for e in entries:
        counts[safe_name(e.name)] = counts.get(safe_name(e.name), 0) + 1
    out, seen = [], set()
    for e in entries:
        name = safe_name(e.name)
        if counts[name] > 1:
            name = safe_name(f"{e.source}-{e.name}")
        base, i = name, 1
        while name in seen:  # the same name twice within one source (should not happen)
            i += 1
            name = f"{base}-{i}"
        seen.add(name)
        out.append(replace(e, name=name))
        if cfg.limit and len(out) >= cfg.limit:
            break
    if not out:
        raise ConfigError("the sources hold no objects (check the roots and options)")
    return out


def _reference_sizes(ref: Any, measure: str, entries: list, where: str) -> list[float]:
    import json


    if isinstance(ref, list):
        return [float(x) for x in ref]
    if isinstance(ref, str) and ref.startswith("source:"):
        j = int(ref.split(":", 1)[1])
        members = [e for e in entries if e.extra.get("source_index") == j]
        if not members:
            raise ConfigError(f"{where}: reference {ref}: that source holds no objects")
        return list(entry_sizes(members, measure).values())
    try:
        data = json.loads(Path(ref).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{where}: cannot read the reference sizes {ref} ({exc})") from exc
    if isinstance(data, dict):
        data = data.get("sizes", data)
        data = list(data.values()) if isinstance(data, dict) else data
    if not isinstance(data, list) or not data:
        raise ConfigError(f"{where}: {ref} must hold a list of sizes in metres or {{name: size}}")
    try:
        return [float(x) for x in data]
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {ref}: sizes must be numbers of metres ({exc})") from exc


def apply_rescaling(cfg: GenerateConfig, entries: list, registered: set[str] | frozenset = frozenset(),
                    log: Any = None) -> list:
    """Entries of sources with a ``rescale`` option get one isotropic factor each (quantile mapping of
    the source's sizes onto the reference's, :func:`qdgset.objects.rescale.rescale_to_reference`),
    folded into the entry's ``scale``; ``extra`` records ``rescale_factor``, ``size_before``,
    ``rescale_measure`` and ``rescale_reference`` (copied into the catalog). Sources whose objects are
    all ``registered`` already are left alone (their factors are in the catalog)."""

    out = list(entries)
    for index, spec in enumerate(cfg.sources):
        if not spec.rescale:
            continue
        rows = [i for i, e in enumerate(out) if e.extra.get("source_index") == index]
        if not rows or all(out[i].name in registered for i in rows):
            continue
        where = f"sources[{index}] ({spec.kind}): rescale"
        measure = spec.rescale.get("measure", "diagonal")
        if log is not None:
            log(f"rescaling {len(rows)} objects of sources[{index}] ({spec.kind}): measuring their sizes")
        sizes = entry_sizes([out[i] for i in rows], measure)
        ref = _reference_sizes(spec.rescale["reference"], measure, out, where)
        res = rescale_to_reference(sizes, ref, measure=measure, source_name=spec.kind,
                                   reference_name=str(spec.rescale["reference"])[:80] if not isinstance(
                                       spec.rescale["reference"], list) else "list")
        for i in rows:
            e = out[i]
            f = res.factor(e.name)
            # size_before is a bounding-box diagonal, like the catalog's size (isotropic: after / factor)
            key = "size_before" if measure == "diagonal" else f"size_before_{measure}"
            out[i] = replace(e, scale=float(e.scale) * f, extra={
                **e.extra, "rescale_factor": f, key: float(sizes[e.name]), "rescale_measure": measure,
                "rescale_reference": res.reference_name,
            })
    return out


def entry_task(entry: Any, cfg: GenerateConfig, root: Path) -> dict:
    """The picklable task description of :func:`prepare_entry` for one source entry."""
    return {
        "entry": entry.to_dict(),
        "root": str(Path(root).resolve()),
        "seed": cfg.seed,
        "augmentations": cfg.augmentations,
        "range": list(cfg.augmentation_range),
    }


def write_mesh_obj(mesh: Any, path: Path, *, header: str = "") -> str:
    """Write ``mesh`` as OBJ (9 decimals, geometry only) atomically unless identical bytes are there;
    return the file's SHA-256."""
    import hashlib

    import trimesh

    text = trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_color=False, include_texture=False, digits=9)
    data = (f"# {header}\n" if header else "") + text
    raw = data.encode()
    sha = hashlib.sha256(raw).hexdigest()
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.is_file() and path.stat().st_size == len(raw) and path.read_bytes() == raw:
        return sha
    write_bytes_atomic(path, raw)
    return sha


def load_dataset_mesh(path: str | os.PathLike) -> Any:
    """A mesh as stored in a dataset (already repaired: read as is, checked)."""

    mesh, _ = load_object_mesh(path, repair=False)
    return mesh


def prepare_entry(task: dict) -> dict:
    """Worker side: prepare one source object and its augmentations (see the module docstring).

    Returns ``{"ok": True, "objects": [row, ...]}`` (core first) or ``{"ok": False, "error": msg}``.
    """

    d = dict(task["entry"])
    d["path"] = Path(d["path"])
    entry = ObjectEntry(**d)
    try:
        return {"ok": True, "objects": _prepare(entry, task)}
    except Exception as exc:  # any failure of one object is recorded, never raised
        return {"ok": False, "name": entry.name, "error": error_text(exc)}


def _prepare(entry: Any, task: dict) -> list[dict]:

    root = Path(task["root"])
    mesh, report = entry.load()
    mesh, simp = simplify_to_size(mesh)
    rel = f"{MESHES_DIR}/{entry.name}.obj"
    sha = write_mesh_obj(mesh, root / rel, header=f"qdgset object {entry.name} (from {entry.uid}), metres")
    stored = load_dataset_mesh(root / rel)
    size = float(np.linalg.norm(stored.extents))
    rep = report.to_dict() if hasattr(report, "to_dict") else {}
    core = {
        "name": entry.name,
        "mesh_file": rel,
        "mesh_sha256": sha,
        "size": size,
        "mass": entry.mass,
        "source": entry.source,
        "source_path": str(entry.path),
        "extra": {
            "kind": "core",
            "category": entry.category,
            "source_uid": entry.uid,
            "load": {k: rep.get(k) for k in ("format", "units", "units_converted", "faces_in", "faces", "watertight", "warnings") if k in rep},
            "simplify": simp.to_dict() if simp.simplified else None,
            **{k: v for k, v in entry.extra.items() if k.startswith(("rescale_", "size_before"))},
            **({"gripper": entry.extra["gripper"]} if entry.extra.get("gripper") else {}),
        },
    }
    rows = [core]
    lo, hi = task["range"]
    for k in range(int(task["augmentations"])):
        aug = augment_mesh(stored, k, seed=int(task["seed"]), low=lo, high=hi, key=entry.name)
        name = augmentation_name(entry.name, k)
        arel = f"{MESHES_DIR}/{name}.obj"
        asha = write_mesh_obj(aug.mesh, root / arel, header=f"qdgset augmentation {k} of {entry.name}, metres")
        rows.append(
            {
                "name": name,
                "mesh_file": arel,
                "mesh_sha256": asha,
                "size": float(np.linalg.norm(aug.mesh.extents)),
                "mass": None if entry.mass is None else float(entry.mass * np.prod(aug.factors)),
                "source": entry.source,
                "source_path": str(entry.path),
                "core_object": entry.name,
                "augmentation_index": k,
                "augmentation": aug.linear,
                "extra": {"kind": "augmented", "category": entry.category, "source_uid": entry.uid, "augmentation": aug.to_dict(),
                          **({"gripper": entry.extra["gripper"]} if entry.extra.get("gripper") else {})},
            }
        )
    return rows


def catalog_rows(prepared: list[dict], cfg: GenerateConfig) -> list[dict]:
    """Prepared rows with the object's task settings (``task_json``: method, budget, protocol, its
    own seed, re-trials, ...; :class:`qdgset.pipeline.objecttask.TaskSettings`) and the columns the
    catalog indexes."""
    method = check_method(cfg.method)
    out = []
    for r in prepared:
        r = dict(r)
        extra = dict(r.pop("extra", {}) or {})
        is_core = r.get("core_object") is None
        seed = object_seed(cfg.seed, r["name"])
        settings = TaskSettings.from_config(cfg, method=method, seed=seed, core=is_core, gripper=extra.pop("gripper", None))
        r.update(
            extra=extra,
            task_json=settings.to_json(),
            budget=settings.budget,
            method=method,
            protocol=cfg.protocol,
            seed=seed,
            bootstrap_from=None if is_core else r["core_object"],
        )
        out.append(r)
    return out


def error_text(exc: BaseException) -> str:
    """One line for a task's failure: a qdgset error's message, else type, message and where it was raised."""

    msg = str(exc).strip() or type(exc).__name__
    if isinstance(exc, QdgsetError):
        return msg
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" at {Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else ""
    return f"{type(exc).__name__}: {msg}{where}"
