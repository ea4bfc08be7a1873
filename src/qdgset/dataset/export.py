"""Export a dataset to other formats: ACRONYM HDF5 files, JSON, one flat Zarr store, or a hand's
grasps for DexGraspBench (:mod:`qdgset.dataset.dexgraspbench`).

Every export copies the meshes to ``OUT/meshes/`` and names them relative to ``OUT`` (ACRONYM's
``mesh_root_dir`` convention: ``os.path.join(OUT, object/file)``).

- ``acronym``: ``OUT/grasps/<name>.h5`` with exactly ACRONYM's keys (``grasps/transforms``,
  ``grasps/qualities/flex/object_in_gripper`` = our robust label, ``object/file``, ``object/scale``,
  ``object/mass``, ``object/com``, ``object/density``, ``object/friction``, ``gripper/type``,
  ``gripper/configuration``), readable by ACRONYM's ``load_grasps``/``load_mesh``.
- ``json``: ``OUT/<name>.json`` with ACRONYM's JSON keys (``transforms``,
  ``quality_flex_object_in_gripper``, ``object``, ``object_scale``) plus all our labels
  (``labels``; NaN quality as ``null``), descriptors, object properties and run attributes.
- ``zarr``: ``OUT/grasps.zarr`` (format version 2), flat arrays over all objects (``transforms``
  (M,4,4), ``object_index`` (M,), ``object_in_gripper``, one array per label, ``descriptors``) and
  per-object metadata as arrays in the group ``objects`` (``name``, ``mesh``, ``scale``, ``mass``,
  ``com`` (K,3), ``density``, ``friction``, ``grasps``, ``offset`` (K+1,: object k's grasps are rows
  ``offset[k]:offset[k+1]``) and ``run``, each object's run record as JSON); needs the optional
  ``zarr`` package. Version 1 kept the per-object metadata in the group attribute ``objects``
  (159 MB of JSON at 40,000 objects).

Each export also writes ``OUT/index.json`` (objects, files, counts, provenance). Camera views
(docs/observations.md) travel too: ``acronym`` and ``json`` copy each object's views file to
``OUT/views/<name>.h5``; ``zarr`` adds a ``views`` group of flat arrays over every view
(``T_object_camera``, ``intrinsics``, ``object_index``, ``point_offsets``, ``points``, ``normals``,
and ``depth`` where every image has the same size).

Exports stream (docs/scale.md): objects are read and converted one at a time, in ``workers``
processes, and the zarr arrays are appended chunk by chunk, so memory is bounded by the largest
object and a chunk, not the dataset. ``OUT`` must be absent or empty; the export is built in a
hidden partial folder renamed to ``OUT`` when complete (:mod:`qdgset.dataset.staging`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from qdgset.atomic import atomic_path, write_bytes_atomic, write_text_atomic
from qdgset.dataset.catalog import open_catalog
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.folder import MESHES_DIR, VIEWS_DIR
from qdgset.dataset.graspfile import GraspSet, read_grasp_file, write_hand_block
from qdgset.dataset.grasps import HAND_QPOS_KEYS, LABEL_DTYPES, LABEL_KEYS
from qdgset.dataset.parallel import ordered_map, resolve_workers
from qdgset.dataset.staging import staged_folder, sweep_partials
from qdgset.util import jsonable

if TYPE_CHECKING:
    from qdgset.observe.views import ViewSet

FORMATS = ("acronym", "json", "zarr", "dexgraspbench")
#: Rows per chunk of the zarr arrays (fewer when the whole export has fewer grasps).
ZARR_CHUNK = 65536
#: Version of the zarr store's layout (root attribute ``version``).
ZARR_VERSION = 2
#: Variable-length UTF-8 strings (zarr's ``string`` data type; numpy's fixed-width ``<U`` has no zarr v3 spec).
_STR = np.dtypes.StringDType()


def write_acronym_file(path: str | os.PathLike, g: GraspSet, mesh_file: str, *, fsync: bool = True) -> Path:
    """One ACRONYM-layout HDF5 file (only ACRONYM's keys, and a hand's block for a hand's grasps:
    ``grasps/hand/*``, ``hand/*``, which ACRONYM's readers skip), written atomically (flushed unless
    ``fsync=False``)."""
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    s = h5py.string_dtype("utf-8")
    with atomic_path(path, fsync=fsync) as tmp:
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
            if g.hand is not None:
                write_hand_block(f, g.hand)
    return path


#: What ``transforms`` are, per kind of gripper (the JSON and zarr exports say it in words).
FRAMES_GRIPPER = "T_object_gripper; gripper: origin at hand base, +z approach, fingers close along x (ACRONYM Franka)"
FRAMES_HAND = ("T_object_G: the hand's grasp frame G (its YAML's frame: origin on the palm face, +z approach, "
               "docs/grippers.md 'Hands'); hand: the synergy and the joint vectors in hand.joint_names order (rad)")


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
        "frames": FRAMES_GRIPPER if g.hand is None else FRAMES_HAND,
        **({} if g.hand is None else {"hand": dict(g.hand)}),
    }


def _zarr_module() -> Any:
    try:
        import zarr
    except ImportError as exc:
        raise DatasetError(
            "export --format zarr needs the optional 'zarr' package: pip install 'qdgset[zarr]'"
        ) from exc
    return zarr


# --------------------------------------------------------------------------------------------
# one object (runs in the worker processes)
# --------------------------------------------------------------------------------------------
def _export_one(task: tuple) -> dict[str, Any]:
    """Worker: read one object, copy its mesh (and views), write its file; return its index entry
    (and, for zarr, the arrays the main process appends)."""
    root, rec, out, fmt, success_only, final = task
    root, out = Path(root), Path(out)
    g = read_grasp_file((root / rec.grasp_file).resolve(), genomes=False)  # no export carries the genomes
    if success_only:
        g = g.success_archive()
    src_mesh = g.mesh_path()
    mesh_file = f"{MESHES_DIR}/{rec.name}{src_mesh.suffix}"
    write_bytes_atomic(_parent(out / mesh_file), src_mesh.read_bytes(), fsync=False)  # synced once, staging
    entry: dict[str, Any] = {"name": rec.name, "mesh": mesh_file, "grasps": len(g), "robust": int(g.robust.sum()),
                             "successes": int(g.success.sum()), "source": rec.source,
                             "core_object": rec.core_object, "protocol": rec.protocol}
    views_path = (root / rec.views_file).resolve() if rec.views_file else None
    has_views = views_path is not None and views_path.is_file()
    res: dict[str, Any] = {"entry": entry}
    if has_views and fmt != "zarr":
        entry["views"] = f"{VIEWS_DIR}/{rec.name}.h5"
        write_bytes_atomic(_parent(out / entry["views"]), views_path.read_bytes(), fsync=False)
    if fmt == "dexgraspbench":
        from qdgset.dataset.dexgraspbench import export_hand_file  # lazy: hands only

        entry.update(export_hand_file(g, out, rec.name, final_out=Path(final)))
    elif fmt == "acronym":
        entry["file"] = f"grasps/{rec.name}.h5"
        write_acronym_file(out / entry["file"], g, mesh_file, fsync=False)
    elif fmt == "json":
        entry["file"] = f"{rec.name}.json"
        write_text_atomic(out / entry["file"], json.dumps(jsonable(_grasp_json(g, mesh_file))), fsync=False)
    else:
        if has_views:
            from qdgset.dataset.views import read_views  # lazy: the views need the observe layer, zarr only

            entry["views"] = "grasps.zarr/views"
            res["views"] = read_views(views_path)
        entry["file"] = "grasps.zarr"
        res["rows"] = {"transforms": g.transforms, "descriptors": g.descriptors,
                       "object_in_gripper": g.labels["robust"], **g.labels}
        if g.hand is not None:  # a hand's rows (the store refuses objects of different hands)
            res["hand"] = {k: g.hand[k] for k in ("synergy",) + HAND_QPOS_KEYS}
            res["hand"]["rest_transforms"] = g.hand.get("rest_transforms", np.full((len(g), 4, 4), np.nan))
            res["hand_names"] = {"joint_names": list(g.hand["joint_names"]), "synergy_names": list(g.hand["synergy_names"])}
        res["object"] = {"name": rec.name, "mesh": mesh_file, "scale": g.obj.scale, "mass": g.obj.mass,
                         "com": g.obj.com, "density": g.obj.density, "friction": g.obj.friction, "grasps": len(g),
                         "run": json.dumps(jsonable(dict(g.run)), sort_keys=True)}
    return res


def _parent(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


# --------------------------------------------------------------------------------------------
# the export
# --------------------------------------------------------------------------------------------
def export_dataset(
    dataset: str | os.PathLike,
    out: str | os.PathLike,
    fmt: str,
    *,
    success_only: bool = False,
    names: Sequence[str] | None = None,
    workers: int | None = None,
    progress: Callable[[int, int, int], None] | None = None,
    notes: list[str] | None = None,
) -> dict[str, Any]:
    """Export the done objects of ``dataset`` to ``out`` in ``fmt`` (see module doc); return the index.

    ``workers``: processes for the per-object conversion (default one per CPU); the output is the
    same whatever their number. ``progress(objects_done, objects, grasps_done)`` after each object.
    Partial exports left by killed runs are removed first (listed in ``notes``).
    """
    if fmt not in FORMATS:
        raise DatasetError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    zarr = _zarr_module() if fmt == "zarr" else None
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DatasetError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(p.name != ".DS_Store" for p in out.iterdir()):
        raise DatasetError(f"{out}: output folder is not empty (an export goes to a new folder)")
    for p in sweep_partials(out):
        if notes is not None:
            notes.append(f"removed {p}, a partial export left by a killed run")
    index: dict[str, Any] = {"format": fmt, "source": str(Path(dataset).resolve()), "objects": []}
    if Path(dataset).is_file():  # one grasp file (a hand's, for DexGraspBench)
        if fmt != "dexgraspbench":
            raise DatasetError(f"{dataset}: a grasp file; the {fmt} export takes a dataset folder")
        from qdgset.dataset.dexgraspbench import export_hand_file, hand_from_file  # lazy: hands only

        g = read_grasp_file(dataset, genomes=False)
        if success_only:
            g = g.success_archive()
        name = g.obj.name or Path(dataset).stem
        hand_from_file(g)  # refused (one line) before any folder is made
        with staged_folder(out) as tmp:
            index["objects"].append(export_hand_file(g, tmp, name, final_out=out.resolve()))
            index["protocols"] = [g.run.get("protocol")]
            write_text_atomic(tmp / "index.json", json.dumps(jsonable(index), indent=1), fsync=False)
        if progress:
            progress(1, 1, index["objects"][0]["grasps"])
        return index
    with open_catalog(dataset) as cat, staged_folder(out) as tmp:
        index["protocols"] = cat.distinct("protocol")
        index["code_versions"] = cat.distinct("code_version")
        filters = dict(status="done", names=names)
        totals = cat.totals(**filters)
        tasks = ((str(cat.root), rec, str(tmp), fmt, success_only, str(out.resolve())) for rec in cat.iter_objects(**filters))
        results = ordered_map(_export_one, tasks, resolve_workers(workers, totals["objects"]))
        writer = _ZarrWriter(zarr, tmp / "grasps.zarr") if fmt == "zarr" else None
        grasps = 0
        for i, res in enumerate(results):
            index["objects"].append(res["entry"])
            grasps += res["entry"]["grasps"]
            if writer is not None:
                writer.add(res)
            if progress:
                progress(i + 1, totals["objects"], grasps)
        if writer is not None:
            writer.close()
        write_text_atomic(tmp / "index.json", json.dumps(jsonable(index), indent=1), fsync=False)
    return index


# --------------------------------------------------------------------------------------------
# zarr: arrays appended chunk by chunk
# --------------------------------------------------------------------------------------------
class _Appender:
    """One zarr array written in whole chunks as rows arrive (memory: at most one chunk of rows).

    Chunks hold ``chunk`` rows, or all rows where there are fewer (the layout of an array written
    in one piece); ``fixed`` chunks (a depth image each) are written as they come.
    """

    def __init__(self, group: Any, key: str, chunk: int = ZARR_CHUNK, *, fixed: bool = False) -> None:
        self.group, self.key, self.chunk, self.fixed = group, key, chunk, fixed
        self.arr: Any = None
        self.shape: tuple | None = None
        self.dtype: Any = None
        self.buf: list[np.ndarray] = []
        self.buffered = 0
        self.written = 0

    def add(self, rows: np.ndarray) -> None:
        rows = np.asarray(rows)
        if self.shape is None:
            self.shape, self.dtype = rows.shape[1:], rows.dtype
        elif rows.shape[1:] != self.shape:
            raise DatasetError(f"zarr export: {self.key} rows of shape {rows.shape[1:]} after {self.shape}")
        self.buf.append(rows.astype(self.dtype, copy=False))
        self.buffered += len(rows)
        if self.buffered >= self.chunk:
            self._flush(whole=True)

    def _flush(self, whole: bool) -> None:
        if not self.buf:
            return
        data = np.concatenate(self.buf) if len(self.buf) > 1 else self.buf[0]
        n = (len(data) // self.chunk) * self.chunk if whole else len(data)
        if n:
            end = self.written + n
            if self.arr is None:
                self.arr = self.group.create_array(self.key, shape=(end,) + self.shape, dtype=self.dtype,
                                                   chunks=(self.chunk,) + self.shape)
            elif end > self.arr.shape[0]:  # room for as many rows again: a resize rewrites the metadata
                self.arr.resize((max(end, 2 * self.arr.shape[0]),) + self.shape)
            self.arr[self.written:end] = data[:n]
            self.written = end
        rest = data[n:]
        self.buf = [rest] if len(rest) else []
        self.buffered = len(rest)

    def close(self, empty: tuple[tuple, Any] | None = None) -> None:
        """Write what is left; an array that got no rows is created empty (``empty``: its shape, dtype)."""
        if self.arr is None and not self.fixed and 0 < self.buffered < self.chunk:
            self.chunk = self.buffered  # fewer rows than a chunk: one chunk of them all
        if self.buffered:
            self._flush(whole=False)
        if self.arr is not None and self.arr.shape[0] != self.written:
            self.arr.resize((self.written,) + self.shape)  # no chunk lies past the rows written
        if self.arr is None:
            shape, dtype = ((0,) + self.shape, self.dtype) if self.shape is not None else empty
            self.group.create_array(self.key, shape=shape, dtype=dtype)


class _ZarrWriter:
    """The zarr export's store, filled object by object (see the module docstring)."""

    def __init__(self, zarr: Any, target: Path) -> None:
        self.root = zarr.open_group(str(target), mode="w")
        self.arrays: dict[str, _Appender] = {}
        self.label_keys: list[str] | None = None
        self.k = 0
        self.rows = 0
        self.meta: dict[str, list] = {k: [] for k in ("name", "mesh", "scale", "mass", "com", "density", "friction",
                                                      "grasps")}
        self.runs: _Appender | None = None
        self.views = _ViewsWriter(self.root)
        self.hand_names: dict | None = None  # the hand of every object's rows (None: a parallel-jaw gripper)

    def _append(self, key: str, rows: np.ndarray) -> None:
        a = self.arrays.get(key)
        if a is None:
            a = self.arrays[key] = _Appender(self.root, key)
        a.add(rows)

    def add(self, res: dict[str, Any]) -> None:
        rows, obj = res["rows"], res["object"]
        n = obj["grasps"]
        labels = [k for k in rows if k in LABEL_DTYPES]
        if self.label_keys is None:
            self.label_keys = labels
        else:  # a label every object does not carry is left out, as when the arrays were concatenated
            self.label_keys = [k for k in self.label_keys if k in labels]
        self._append("transforms", rows["transforms"])
        self._append("object_index", np.full(n, self.k, np.int32))
        self._append("descriptors", rows["descriptors"])
        self._append("object_in_gripper", rows["object_in_gripper"])
        for k in self.label_keys:
            self._append(k, rows[k])
        self._add_hand(res, n)
        for key in self.meta:
            self.meta[key].append(obj[key])
        if self.runs is None:
            self.runs = _Appender(self.root, "objects/run", 1024)
        self.runs.add(np.array([obj["run"]], dtype=_STR))
        if "views" in res:
            self.views.add(self.k, res["views"])
        self.k += 1
        self.rows += n

    def _add_hand(self, res: dict[str, Any], n: int) -> None:
        """A hand's rows under ``hand/`` (one hand per store: the columns are its joints)."""
        names = res.get("hand_names")
        if self.k == 0:
            self.hand_names = names
        elif names != self.hand_names:
            raise DatasetError("export --format zarr: the objects were grasped by different grippers or hands "
                               f"({'a parallel-jaw gripper' if not names else 'hand joints ' + ', '.join(names['joint_names'][:3]) + ', ...'} "
                               "against the first object's); export them separately (qdgset subset --gripper)")
        if names:
            for k, v in res["hand"].items():
                self._append(f"hand/{k}", v)

    def close(self) -> None:
        if self.k == 0:
            for key, a in (("transforms", np.zeros((0, 4, 4))), ("object_index", np.zeros(0, np.int32)),
                           ("descriptors", np.zeros((0, 3))), ("object_in_gripper", np.zeros(0, np.int8))):
                self.root.create_array(key, shape=a.shape, dtype=a.dtype)
            for k in LABEL_KEYS:
                self.root.create_array(k, shape=(0,), dtype=LABEL_DTYPES[k])
        for key, a in self.arrays.items():
            a.close()
            if key in LABEL_DTYPES and key not in (self.label_keys or []):
                del self.root[key]
        self._close_objects()
        self.views.close()
        hand = self.hand_names
        self.root.attrs.update({
            "format": "qdgset-zarr", "version": ZARR_VERSION, "objects": self.k, "grasps": self.rows,
            "frames": ("T_object_gripper (ACRONYM Franka gripper frame)" if not hand else FRAMES_HAND)
                      + "; object_index indexes the arrays of 'objects'",
            **({"hand": hand} if hand else {}),
        })

    def _close_objects(self) -> None:
        g = self.root.require_group("objects")
        k = self.k
        for key, vals in self.meta.items():
            if key in ("name", "mesh"):
                a = np.array(vals, dtype=_STR)
            elif key == "com":
                a = np.array(vals, dtype=np.float64).reshape(k, 3)
            elif key == "grasps":
                a = np.array(vals, dtype=np.int64)
            else:
                a = np.array(vals, dtype=np.float64)
            g.create_array(key, data=a, chunks=(max(1, min(max(k, 1), 65536)),) + a.shape[1:])
        offsets = np.concatenate([[0], np.cumsum(np.asarray(self.meta["grasps"], dtype=np.int64))]).astype(np.int64)
        g.create_array("offset", data=offsets, chunks=(min(len(offsets), 65536),))
        if self.runs is not None:
            self.runs.close()
        else:
            g.create_array("run", shape=(0,), dtype=_STR)


class _ViewsWriter:
    """The zarr export's ``views`` group, appended object by object (depth images kept only where
    every view has the same size, as before)."""

    KEYS = ("T_object_camera", "intrinsics", "object_index", "point_offsets", "points", "normals", "depth")

    def __init__(self, root: Any) -> None:
        self.root = root
        self.group = None
        self.arrays: dict[str, _Appender] = {}
        self.points = 0
        self.depth_shape: tuple | None = None
        self.depth_ok = True

    def _append(self, key: str, rows: np.ndarray, chunk: int = ZARR_CHUNK) -> None:
        a = self.arrays.get(key)
        if a is None:
            if self.group is None:
                self.group = self.root.create_group("views")
            a = self.arrays[key] = _Appender(self.group, key, chunk, fixed=chunk == 1)
        a.add(rows)

    def add(self, k: int, v: ViewSet) -> None:
        n = len(v)
        self._append("T_object_camera", v.T_object_camera)
        self._append("intrinsics", np.tile(v.intrinsics.as_array(), (n, 1)))
        self._append("object_index", np.full(n, k, np.int32))
        self._append("point_offsets", (v.offsets[:-1] + self.points).astype(np.int64))
        self._append("points", v.points)
        self._append("normals", v.normals)
        self.points += int(v.offsets[-1])
        if self.depth_shape is None:
            self.depth_shape = v.depth.shape[1:]
        if v.depth.shape[1:] != self.depth_shape:
            self.depth_ok = False
        if self.depth_ok:
            self._append("depth", v.depth, chunk=1)

    def close(self) -> None:
        if self.group is None:
            return
        self._append("point_offsets", np.array([self.points], dtype=np.int64))
        for key, a in self.arrays.items():
            a.close()
        if not self.depth_ok and "depth" in self.arrays:
            del self.group["depth"]

