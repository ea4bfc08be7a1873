"""Export a dataset to other formats: ACRONYM HDF5 files, JSON, or one flat Zarr store.

Every export copies the meshes to ``OUT/meshes/`` and names them relative to ``OUT`` (ACRONYM's
``mesh_root_dir`` convention: ``os.path.join(OUT, object/file)``).

- ``acronym``: ``OUT/grasps/<name>.h5`` with exactly ACRONYM's keys (``grasps/transforms``,
  ``grasps/qualities/flex/object_in_gripper`` = our robust label, ``object/file``, ``object/scale``,
  ``object/mass``, ``object/com``, ``object/density``, ``object/friction``, ``gripper/type``,
  ``gripper/configuration``), readable by ACRONYM's ``load_grasps``/``load_mesh``.
- ``json``: ``OUT/<name>.json`` with ACRONYM's JSON keys (``transforms``,
  ``quality_flex_object_in_gripper``, ``object``, ``object_scale``) plus all our labels
  (``labels``; NaN quality as ``null``), descriptors, object properties and run attributes.
- ``zarr``: ``OUT/grasps.zarr``, flat arrays over all objects (``transforms`` (M,4,4),
  ``object_index`` (M,), one array per label, ``descriptors``) and per-object metadata in the
  group attribute ``objects``; needs the optional ``zarr`` package.

Each export also writes ``OUT/index.json`` (objects, files, counts, provenance). Camera views
(docs/observations.md) travel too: ``acronym`` and ``json`` copy each object's views file to
``OUT/views/<name>.h5``; ``zarr`` adds a ``views`` group of flat arrays over every view
(``T_object_camera``, ``intrinsics``, ``object_index``, ``point_offsets``, ``points``, ``normals``,
and ``depth`` where every image has the same size).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.atomic import atomic_path, copy_atomic, write_text_atomic
from qdgset.dataset.catalog import open_catalog
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.folder import MESHES_DIR
from qdgset.dataset.graspfile import GraspSet, read_grasp_file
from qdgset.dataset.grasps import LABEL_DTYPES, LABEL_KEYS
from qdgset.dataset.views import VIEWS_DIR, read_views
from qdgset.observe.views import ViewSet
from qdgset.util import jsonable

FORMATS = ("acronym", "json", "zarr")


def write_acronym_file(path: str | os.PathLike, g: GraspSet, mesh_file: str) -> Path:
    """One ACRONYM-layout HDF5 file (only ACRONYM's keys), written atomically."""
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    s = h5py.string_dtype("utf-8")
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.create_dataset("grasps/transforms", data=g.transforms)
            f.create_dataset("grasps/qualities/flex/object_in_gripper", data=g.labels["robust"].astype(np.int8))
            f.create_dataset("object/file", data=mesh_file, dtype=s)
            f.create_dataset("object/scale", data=np.float64(g.obj.scale))
            f.create_dataset("object/mass", data=np.float64(g.obj.mass))
            f.create_dataset("object/com", data=g.obj.com)
            f.create_dataset("object/density", data=np.float64(g.obj.density))
            f.create_dataset("object/friction", data=np.float64(g.obj.friction))
            f.create_dataset("gripper/type", data=g.gripper_type, dtype=s)
            cfg = g.gripper_configuration
            if isinstance(cfg, str):
                f.create_dataset("gripper/configuration", data=cfg, dtype=s)
            else:
                f.create_dataset("gripper/configuration", data=np.asarray(cfg, dtype=np.float64))
    return path


def _grasp_json(g: GraspSet, mesh_file: str) -> dict[str, Any]:
    return {
        "object": mesh_file,
        "object_scale": g.obj.scale,
        "transforms": g.transforms,
        "quality_flex_object_in_gripper": g.labels["robust"],
        "labels": dict(g.labels),
        "descriptors": g.descriptors,
        "object_info": {
            "name": g.obj.name,
            "file": mesh_file,
            "scale": g.obj.scale,
            "mass": g.obj.mass,
            "com": g.obj.com,
            "density": g.obj.density,
            "friction": g.obj.friction,
            "sha256": g.obj.sha256,
        },
        "gripper": {"type": g.gripper_type, "configuration": g.gripper_configuration},
        "run": dict(g.run),
        "frames": "T_object_gripper; gripper: origin at hand base, +z approach, fingers close along x (ACRONYM Franka)",
    }


def _zarr_module() -> Any:
    try:
        import zarr
    except ImportError as exc:
        raise DatasetError(
            "export --format zarr needs the optional 'zarr' package: pip install 'qdgset[zarr]'"
        ) from exc
    return zarr


def export_dataset(
    dataset: str | os.PathLike,
    out: str | os.PathLike,
    fmt: str,
    *,
    success_only: bool = False,
    names: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Export the done objects of ``dataset`` to ``out`` in ``fmt`` (see module doc); return the index."""
    if fmt not in FORMATS:
        raise DatasetError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    zarr = _zarr_module() if fmt == "zarr" else None
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DatasetError(f"{out}: exists and is not a folder")
    target = out / "grasps.zarr"
    if fmt == "zarr" and target.exists():
        raise DatasetError(f"{target} exists already (choose a new --out)")
    out.mkdir(parents=True, exist_ok=True)
    index: dict[str, Any] = {"format": fmt, "source": str(Path(dataset).resolve()), "objects": []}
    flat: list[tuple[str, GraspSet, str]] = []
    view_sets: list[tuple[int, ViewSet]] = []
    with open_catalog(dataset) as cat:
        index["protocols"] = cat.distinct("protocol")
        index["code_versions"] = cat.distinct("code_version")
        for rec in cat.objects(status="done", names=names):
            g = read_grasp_file(cat.absolute(rec.grasp_file))
            if success_only:
                g = g.success_archive()
            src_mesh = g.mesh_path()
            mesh_file = f"{MESHES_DIR}/{rec.name}{src_mesh.suffix}"
            copy_atomic(src_mesh, out / mesh_file)
            entry = {"name": rec.name, "mesh": mesh_file, "grasps": len(g), "robust": int(g.robust.sum()),
                     "successes": int(g.success.sum()), "source": rec.source, "core_object": rec.core_object,
                     "protocol": rec.protocol}
            views_path = cat.absolute(rec.views_file) if rec.views_file else None
            if views_path is not None and views_path.is_file():
                if fmt == "zarr":
                    entry["views"] = "grasps.zarr/views"
                else:
                    entry["views"] = f"{VIEWS_DIR}/{rec.name}.h5"
                    copy_atomic(views_path, out / entry["views"])
            if fmt == "acronym":
                entry["file"] = f"grasps/{rec.name}.h5"
                write_acronym_file(out / entry["file"], g, mesh_file)
            elif fmt == "json":
                entry["file"] = f"{rec.name}.json"
                write_text_atomic(out / entry["file"], json.dumps(jsonable(_grasp_json(g, mesh_file))))
            else:
                entry["file"] = "grasps.zarr"
                flat.append((rec.name, g, mesh_file))
                if "views" in entry:
                    view_sets.append((len(flat) - 1, read_views(views_path)))
            index["objects"].append(entry)
    if fmt == "zarr":
        _write_zarr(zarr, target, flat, view_sets)
    write_text_atomic(out / "index.json", json.dumps(jsonable(index), indent=1))
    return index


def _view_arrays(view_sets: list[tuple[int, ViewSet]]) -> dict[str, np.ndarray]:
    """Flat arrays over every view of every object (the zarr export's ``views`` group)."""
    if not view_sets:
        return {}
    counts = [int(v.offsets[-1]) for _, v in view_sets]
    starts = np.cumsum([0] + counts)[:-1]
    out = {
        "T_object_camera": np.concatenate([v.T_object_camera for _, v in view_sets]),
        "intrinsics": np.concatenate([np.tile(v.intrinsics.as_array(), (len(v), 1)) for _, v in view_sets]),
        "object_index": np.concatenate([np.full(len(v), i, np.int32) for i, v in view_sets]),
        "point_offsets": np.concatenate([v.offsets[:-1] + s for (_, v), s in zip(view_sets, starts)]
                                        + [np.array([sum(counts)])]).astype(np.int64),
        "points": np.concatenate([v.points for _, v in view_sets]),
        "normals": np.concatenate([v.normals for _, v in view_sets]),
    }
    if len({v.depth.shape[1:] for _, v in view_sets}) == 1:
        out["depth"] = np.concatenate([v.depth for _, v in view_sets])
    return out


def _write_zarr(zarr: Any, target: Path, flat: list[tuple[str, GraspSet, str]],
                view_sets: list[tuple[int, ViewSet]] | None = None) -> None:

    sets = [g for _, g, _ in flat]
    label_keys = [k for k in (sets[0].labels if sets else LABEL_KEYS) if all(k in g.labels for g in sets)]
    arrays: dict[str, np.ndarray] = {
        "transforms": np.concatenate([g.transforms for g in sets]) if sets else np.zeros((0, 4, 4)),
        "object_index": np.concatenate([np.full(len(g), i, np.int32) for i, g in enumerate(sets)])
        if sets else np.zeros(0, np.int32),
        "descriptors": np.concatenate([g.descriptors for g in sets]) if sets else np.zeros((0, 3)),
        "object_in_gripper": np.concatenate([g.labels["robust"] for g in sets]) if sets else np.zeros(0, np.int8),
    }
    for k in label_keys:
        arrays[k] = np.concatenate([g.labels[k] for g in sets]) if sets else np.zeros(0, LABEL_DTYPES[k])
    objects = [
        {"name": name, "mesh": mesh, "scale": g.obj.scale, "mass": g.obj.mass, "com": g.obj.com,
         "density": g.obj.density, "friction": g.obj.friction, "grasps": len(g), "run": dict(g.run)}
        for name, g, mesh in flat
    ]
    with atomic_path(target, fsync=False) as tmp:  # a folder: renamed whole, files not fsynced
        root = zarr.open_group(str(tmp), mode="w")
        for key, a in arrays.items():
            if a.shape[0] == 0:
                root.create_array(key, shape=a.shape, dtype=a.dtype)
            else:
                chunks = (min(a.shape[0], 65536),) + a.shape[1:]
                root.create_array(key, data=a, chunks=chunks)
        views = _view_arrays(view_sets or [])
        if views:
            group = root.create_group("views")
            for key, a in views.items():
                chunks = (1,) + a.shape[1:] if key == "depth" else (min(a.shape[0], 65536),) + a.shape[1:]
                group.create_array(key, data=a, chunks=chunks)
        root.attrs.update(jsonable({
            "format": "qdgset-zarr", "version": 1, "objects": objects,
            "frames": "T_object_gripper (ACRONYM Franka gripper frame); object_index indexes 'objects'",
        }))
