"""The per-object grasp file: ACRONYM's HDF5 layout plus qdgset's labels and provenance
(docs/file-format.md). The grasps in memory (:class:`GraspSet`, :class:`ObjectInfo`, the label
keys) are :mod:`qdgset.dataset.grasps`, importable from here too.

Layout (fixed; extend, never rename)::

    grasps/transforms                          float64 (N,4,4)  T_object_gripper (docs/conventions.md)
    grasps/qualities/flex/object_in_gripper    int8 (N,)        = robust (ACRONYM readers' success label)
    grasps/qualities/qdgset/valid              int8 (N,)        no hand/object penetration at the pose
    grasps/qualities/qdgset/touched            int8 (N,)        object touches the fingers after closing
    grasps/qualities/qdgset/success            int8 (N,)        both fingers in contact after closing
    grasps/qualities/qdgset/fitness            int8 (N,)        shakes survived, 0..2
    grasps/qualities/qdgset/robust             int8 (N,)        held after both shakes
    grasps/qualities/qdgset/quality            float64 (N,)     DR success fraction, NaN = not measured
    grasps/qualities/qdgset/dr_holds|dr_trials int32 (N,)       optional: DR trials held / run
    grasps/qualities/<other>/<key>             (N,)             optional extra label sets (e.g. acronym/...)
    grasps/descriptors                         float64 (N,3)    wrist (hand base) position, object frame
    grasps/genomes                             float64 (N,G)    optional, where a search made them
    object/file                                str              mesh path RELATIVE to the grasp file's folder
    object/scale, mass, density, friction      float            (NaN where unknown)
    object/com                                 float64 (3,)     centre of mass, object mesh frame
    object/name, object/sha256                 str              optional; sha256 = of the mesh FILE's bytes
    gripper/type                               str              "panda"
    gripper/configuration                      str or float     e.g. opening width 0.08 or a JSON string
    run/ (attributes)                          the run record (:mod:`qdgset.dataset.runrecord`): method,
                                               protocol, protocol_settings, seed, code_version, counts, ...;
                                               optional lineage core_object, augmentation (3x3), ...

ACRONYM loaders read ``grasps/transforms``, ``grasps/qualities/flex/object_in_gripper``,
``object/file`` and ``object/scale`` and find the mesh as ``os.path.join(mesh_root_dir, object/file)``:
for a qdgset file, pass the grasp file's folder as ``mesh_root_dir``.

Files are written atomically (:mod:`qdgset.atomic`: temporary file in the same folder, fsync,
``os.replace``): a killed writer never leaves a half-written file under the final name.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from qdgset import code_version
from qdgset.atomic import TEMP_SUFFIX, atomic_path
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.runrecord import normalize_run
from qdgset.dataset.grasps import (
    LABEL_KEYS,
    OBJECT_FLOATS,
    OPTIONAL_LABEL_KEYS,
    GraspSet,
    ObjectInfo,
)

#: Version of this layout, stored as the root attribute ``qdgset_format``.
FORMAT_VERSION = 1
#: ``run/`` attributes every grasp file carries (``code_version`` is filled in when missing).
REQUIRED_RUN_KEYS = (
    "method",
    "protocol",
    "seed",
    "code_version",
    "evaluations_total",
    "evaluations_valid_first",
    "elapsed_s",
)
#: Optional lineage attributes of ``run/``.
LINEAGE_KEYS = ("source", "core_object", "augmentation", "bootstrap_from")
_QUAL = "grasps/qualities"
_FLEX = "grasps/qualities/flex/object_in_gripper"
_OURS = "grasps/qualities/qdgset"


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------
def _attr_value(key: str, value: Any) -> Any:
    if isinstance(value, (str, bytes, bool, int, float, np.generic, np.ndarray)):
        return value
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (list, tuple)):
        a = np.asarray(value)
        if a.dtype.kind in "biuf":
            return a
        return json.dumps(value)
    if isinstance(value, Mapping):
        return json.dumps(value, sort_keys=True, default=str)
    raise TypeError(f"run attribute {key!r}: cannot store a {type(value).__name__}")


def relative_mesh_file(mesh_path: str | os.PathLike, grasp_file: str | os.PathLike) -> str:
    """``object/file`` for a mesh: its path relative to the grasp file's folder, ``/`` separators."""
    rel = os.path.relpath(Path(mesh_path).resolve(), Path(grasp_file).resolve().parent)
    return rel.replace(os.sep, "/")


def _write_h5(f: Any, g: GraspSet, compression: str | None) -> None:
    import h5py

    n = len(g)
    opts: dict[str, Any] = {}
    if compression and n > 0:
        opts = {"compression": compression, "shuffle": True}
    f.attrs["qdgset_format"] = FORMAT_VERSION
    f.create_dataset("grasps/transforms", data=g.transforms, **opts)
    f.create_dataset(_FLEX, data=g.labels["robust"].astype(np.int8), **opts)
    for key, arr in g.labels.items():
        f.create_dataset(f"{_OURS}/{key}", data=arr, **opts)
    for key, arr in g.extra_qualities.items():
        if key.startswith("qdgset/") or key == "flex/object_in_gripper":
            raise ValueError(f"extra quality {key!r} collides with a reserved key")
        f.create_dataset(f"{_QUAL}/{key}", data=arr, **opts)
    f.create_dataset("grasps/descriptors", data=g.descriptors, **opts)
    if g.genomes is not None:
        f.create_dataset("grasps/genomes", data=g.genomes, **opts)
    str_dt = h5py.string_dtype("utf-8")
    o = g.obj
    f.create_dataset("object/file", data=o.file, dtype=str_dt)
    for key in OBJECT_FLOATS:
        f.create_dataset(f"object/{key}", data=np.float64(getattr(o, key)))
    f.create_dataset("object/com", data=o.com)
    if o.name is not None:
        f.create_dataset("object/name", data=o.name, dtype=str_dt)
    if o.sha256 is not None:
        f.create_dataset("object/sha256", data=o.sha256, dtype=str_dt)
    for key, value in o.extra.items():
        if isinstance(value, str):
            f.create_dataset(f"object/{key}", data=value, dtype=str_dt)
        else:
            f.create_dataset(f"object/{key}", data=np.asarray(value))
    f.create_dataset("gripper/type", data=g.gripper_type, dtype=str_dt)
    cfg = g.gripper_configuration
    if isinstance(cfg, Mapping):
        cfg = json.dumps(cfg, sort_keys=True)
    if isinstance(cfg, str):
        f.create_dataset("gripper/configuration", data=cfg, dtype=str_dt)
    else:
        f.create_dataset("gripper/configuration", data=np.asarray(cfg, dtype=np.float64))
    run = f.create_group("run")
    for key, value in g.run.items():
        if value is None:
            continue
        if key == "augmentation":
            value = np.asarray(value, dtype=np.float64).reshape(3, 3)
        run.attrs[key] = _attr_value(key, value)


def write_grasp_file(
    path: str | os.PathLike,
    grasps: GraspSet,
    *,
    mesh_path: str | os.PathLike | None = None,
    compression: str | None = "gzip",
    check: bool = True,
) -> Path:
    """Write ``grasps`` to ``path`` atomically; return the path.

    ``mesh_path`` (absolute, or relative to the current directory), when given, sets ``object/file``
    to that mesh's path relative to the grasp file. ``run`` must hold :data:`REQUIRED_RUN_KEYS`
    (``code_version`` is filled in when missing). With ``check``, values are checked first
    (:meth:`GraspSet.check`). The data go to a temporary file in the same folder, which is fsynced
    and then renamed over ``path``: readers see the old file or the new one, never a partial one.
    """
    import h5py

    path = Path(path)
    g = grasps
    if mesh_path is not None:
        g = replace(g, obj=replace(g.obj, file=relative_mesh_file(mesh_path, path)))
    run = dict(g.run)
    run.setdefault("code_version", code_version())
    missing = [k for k in REQUIRED_RUN_KEYS if run.get(k) is None]
    if missing:
        raise ValueError(f"{path}: run attributes {missing} are missing (needed: {list(REQUIRED_RUN_KEYS)})")
    g = replace(g, run=run)
    if check:
        g.check(name=str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w", libver="earliest") as f:
            _write_h5(f, g, compression)
    grasps.path = path
    if mesh_path is not None:
        grasps.obj.file = g.obj.file
    return path


def remove_stale_temp_files(folder: str | os.PathLike, *, older_than_s: float = 3600.0) -> list[Path]:
    """Delete temporary files left by killed writers in ``folder`` (older than ``older_than_s``)."""
    removed = []
    now = time.time()
    for p in Path(folder).glob(f".*{TEMP_SUFFIX}"):
        try:
            if now - p.stat().st_mtime >= older_than_s:
                p.unlink()
                removed.append(p)
        except FileNotFoundError:
            pass
    return removed


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------
def _py(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "SO" and value.ndim == 0:
            return _py(value[()])
        return value
    if isinstance(value, np.generic):
        return value.item()
    return value


def read_str(ds: Any) -> str:
    """A string dataset's value as text (h5py gives bytes, str or a one-element array)."""
    v = ds[()]
    if isinstance(v, np.ndarray):
        v = v.reshape(-1)[0] if v.size else b""
    return v.decode("utf-8") if isinstance(v, (bytes, np.bytes_)) else str(v)


def open_h5(path: str | os.PathLike) -> Any:
    """Open an HDF5 file for reading, turning missing/corrupt files into DatasetError."""
    import h5py

    p = Path(path)
    if not p.exists():
        raise DatasetError(f"{p}: no such grasp file")
    if p.is_dir():
        raise DatasetError(f"{p}: is a directory, not a grasp file")
    try:
        return h5py.File(p, "r")
    except OSError as exc:
        raise DatasetError(f"{p}: not a readable HDF5 file (truncated or corrupt?): {exc}") from exc


class _Reader:
    """Checked access to one open grasp file: every missing key or wrong shape is a DatasetError
    naming the file and the key."""

    def __init__(self, f: Any, path: Path) -> None:
        self.f, self.p = f, path
        self.n = 0

    def need(self, key: str) -> Any:
        import h5py

        f = self.f
        if key not in f:
            hint = ""
            if key.startswith(_OURS) and _FLEX in f:
                hint = " (an ACRONYM file? import it with `qdgset import-acronym`)"
            raise DatasetError(f"{self.p}: missing {key!r}{hint}")
        obj = f[key]
        if not isinstance(obj, h5py.Dataset):
            raise DatasetError(f"{self.p}: {key!r} is not a dataset")
        return obj

    def rows(self, key: str, ndim: int = 1) -> np.ndarray:
        a = np.asarray(self.need(key)[()])
        if a.ndim != ndim or a.shape[0] != self.n:
            raise DatasetError(f"{self.p}: {key!r} has shape {a.shape}, expected {self.n} rows")
        return a

    def transforms(self) -> np.ndarray:
        t = np.asarray(self.need("grasps/transforms")[()], dtype=np.float64)
        if t.ndim != 3 or t.shape[1:] != (4, 4):
            raise DatasetError(f"{self.p}: grasps/transforms has shape {t.shape}, expected (N,4,4)")
        self.n = t.shape[0]
        return t

    def labels(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """(qdgset labels, extra label sets) by key."""
        import h5py

        labels = {k: self.rows(f"{_OURS}/{k}") for k in LABEL_KEYS}
        for k in OPTIONAL_LABEL_KEYS:
            if f"{_OURS}/{k}" in self.f:
                labels[k] = self.rows(f"{_OURS}/{k}")
        extra_q: dict[str, np.ndarray] = {}

        def visit(name: str, obj: Any) -> None:
            if isinstance(obj, h5py.Dataset) and not name.startswith("qdgset/") and name != "flex/object_in_gripper":
                extra_q[name] = self.rows(f"{_QUAL}/{name}")

        self.f[_QUAL].visititems(visit)
        return labels, extra_q

    def object_info(self) -> ObjectInfo:
        import h5py

        f = self.f
        kw: dict[str, Any] = {"file": read_str(self.need("object/file"))}
        for key in OBJECT_FLOATS:
            kw[key] = float(np.asarray(self.need(f"object/{key}")[()]).reshape(-1)[0])
        com = np.asarray(self.need("object/com")[()], dtype=np.float64).reshape(-1)
        if com.shape != (3,):
            raise DatasetError(f"{self.p}: object/com has {com.size} components, expected 3")
        kw["com"] = com
        extra: dict[str, Any] = {}
        for key, ds in f["object"].items():
            if key in ("file", "com", "name", "sha256") + OBJECT_FLOATS or not isinstance(ds, h5py.Dataset):
                continue
            v = ds[()]
            extra[key] = read_str(ds) if isinstance(v, (bytes, str)) else np.asarray(v)
        for key in ("name", "sha256"):
            if f"object/{key}" in f:
                kw[key] = read_str(f[f"object/{key}"])
        return ObjectInfo(**kw, extra=extra)

    def gripper(self) -> tuple[str, Any]:
        """(gripper/type, gripper/configuration: a width in m, an array or a JSON string)."""
        gripper_type = read_str(self.need("gripper/type"))
        cfg_ds = self.need("gripper/configuration")
        cfg_v = cfg_ds[()]
        if isinstance(cfg_v, (bytes, str)):
            return gripper_type, read_str(cfg_ds)
        cfg_a = np.asarray(cfg_v, dtype=np.float64)
        return gripper_type, float(cfg_a) if cfg_a.ndim == 0 else cfg_a

    def run(self) -> dict[str, Any]:
        if "run" not in self.f:
            raise DatasetError(f"{self.p}: missing group 'run'")
        run = normalize_run({k: _py(v) for k, v in self.f["run"].attrs.items()})
        missing = [k for k in REQUIRED_RUN_KEYS if k not in run]
        if missing:
            raise DatasetError(f"{self.p}: run attributes {missing} are missing")
        return run


def read_grasp_file(path: str | os.PathLike, *, check: bool = True) -> GraspSet:
    """Read and validate a qdgset grasp file; raise DatasetError naming the file and the problem.

    Checks that every fixed key is present with consistent shapes; with ``check`` also the values
    (:meth:`GraspSet.check`). ACRONYM files without qdgset labels are refused (use
    :func:`qdgset.dataset.acronym.read_acronym_file` or ``qdgset import-acronym``). ``run`` holds
    the run record's keys (older files' keys read as aliases, :func:`normalize_run`).
    """
    p = Path(path)
    f = open_h5(p)
    try:
        with f:
            r = _Reader(f, p)
            transforms = r.transforms()
            flex = r.rows(_FLEX)
            labels, extra_q = r.labels()
            descriptors = r.rows("grasps/descriptors", 2)
            genomes = r.rows("grasps/genomes", 2) if "grasps/genomes" in f else None
            obj = r.object_info()
            gripper_type, cfg = r.gripper()
            run = r.run()
    except DatasetError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise DatasetError(f"{p}: corrupt grasp file ({type(exc).__name__}: {exc})") from exc
    try:
        g = GraspSet(transforms=transforms, labels=labels, obj=obj, run=run, descriptors=descriptors, genomes=genomes,
                     gripper_type=gripper_type, gripper_configuration=cfg, extra_qualities=extra_q, path=p)
    except ValueError as exc:
        raise DatasetError(f"{p}: {exc}") from exc
    if not np.array_equal(flex.astype(np.int64), g.labels["robust"].astype(np.int64)):
        raise DatasetError(f"{p}: {_FLEX} differs from {_OURS}/robust (they must be equal)")
    if check:
        g.check(name=str(p))
    return g


def read_run_attrs(path: str | os.PathLike) -> dict[str, Any]:
    """Only the ``run/`` attributes of a grasp file (cheap; for catalogs and provenance checks)."""
    p = Path(path)
    f = open_h5(p)
    try:
        with f:
            if "run" not in f:
                raise DatasetError(f"{p}: missing group 'run'")
            return normalize_run({k: _py(v) for k, v in f["run"].attrs.items()})
    except DatasetError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise DatasetError(f"{p}: corrupt grasp file ({type(exc).__name__}: {exc})") from exc


def file_sha256(path: str | os.PathLike, *, chunk: int = 1 << 20) -> str:
    """SHA-256 hex digest of a file's bytes."""
    import hashlib

    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            while True:
                b = fh.read(chunk)
                if not b:
                    break
                h.update(b)
    except FileNotFoundError as exc:
        raise DatasetError(f"{path}: no such file") from exc
    return h.hexdigest()
