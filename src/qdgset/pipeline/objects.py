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
import secrets
import traceback
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.errors import ConfigError
from qdgset.pipeline.config import GenerateConfig
from qdgset.pipeline.seeds import object_seed

MESHES_DIR = "meshes"
GRASPS_DIR = "grasps"
TEMP_SUFFIX = ".tmp"


def augmentation_name(core: str, index: int) -> str:
    """``<core>_augNNN`` (as ``qdgset augment`` names its files)."""
    return f"{core}_aug{int(index):03d}"


def enumerate_objects(cfg: GenerateConfig) -> list[Any]:
    """Every source entry of the config (sorted within a source, sources in order), limits applied.

    Names are made file-safe; a name given by several sources is prefixed by its source
    (``ycb-025_mug``). ConfigError for an unreadable source.
    """
    from qdgset.dataset.catalog import safe_name
    from qdgset.objects.sources import _mass_table, iter_source

    global_masses = _mass_table(None, cfg.masses) if cfg.masses is not None else {}
    entries = []
    for spec in cfg.sources:
        got = []
        for e in iter_source(spec.kind, spec.root, masses=spec.masses, **spec.options):
            if e.mass is None and e.name in global_masses:
                e = replace(e, mass=global_masses[e.name])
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
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{TEMP_SUFFIX}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return sha


def load_dataset_mesh(path: str | os.PathLike) -> Any:
    """A mesh as stored in a dataset (already repaired: read as is, checked)."""
    from qdgset.objects.load import load_object_mesh

    mesh, _ = load_object_mesh(path, repair=False)
    return mesh


def prepare_entry(task: dict) -> dict:
    """Worker side: prepare one source object and its augmentations (see the module docstring).

    Returns ``{"ok": True, "objects": [row, ...]}`` (core first) or ``{"ok": False, "error": msg}``.
    """
    from qdgset.objects.sources import ObjectEntry

    d = dict(task["entry"])
    d["path"] = Path(d["path"])
    entry = ObjectEntry(**d)
    try:
        return {"ok": True, "objects": _prepare(entry, task)}
    except Exception as exc:  # any failure of one object is recorded, never raised
        return {"ok": False, "name": entry.name, "error": _error_text(exc)}


def _prepare(entry: Any, task: dict) -> list[dict]:
    from qdgset.objects.augment import augment_mesh
    from qdgset.objects.simplify import simplify_to_size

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
                "extra": {"kind": "augmented", "category": entry.category, "source_uid": entry.uid, "augmentation": aug.to_dict()},
            }
        )
    return rows


def catalog_rows(prepared: list[dict], cfg: GenerateConfig) -> list[dict]:
    """Add the run settings (method, budget, protocol, per-object seed, DR trials, ...) to prepared rows."""
    from qdgset.pipeline.searching import check_method

    method = check_method(cfg.method)
    out = []
    for r in prepared:
        r = dict(r)
        extra = dict(r.pop("extra", {}) or {})
        is_core = r.get("core_object") is None
        extra.update(
            dr_trials=cfg.dr_trials,
            batch_size=cfg.batch_size,
            keep=cfg.keep,
            density=cfg.density,
            friction=cfg.friction,
            transfer_threshold=cfg.transfer_threshold,
            settings_hash=cfg.settings_hash(),
        )
        r.update(
            extra=extra,
            budget=cfg.budget if is_core else cfg.continue_budget,
            method=method,
            protocol=cfg.protocol,
            seed=object_seed(cfg.seed, r["name"]),
            bootstrap_from=None if is_core else r["core_object"],
        )
        out.append(r)
    return out


def _error_text(exc: BaseException) -> str:
    from qdgset.errors import QdgsetError

    msg = str(exc).strip() or type(exc).__name__
    if isinstance(exc, QdgsetError):
        return msg
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" at {Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else ""
    return f"{type(exc).__name__}: {msg}{where}"
