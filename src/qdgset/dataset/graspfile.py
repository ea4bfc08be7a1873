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
    grasps/qualities/qdgset/hold_estimate      float64 (N,)     optional: posterior mean hold probability
    grasps/qualities/qdgset/hold_lower         float64 (N,)     optional: its lower bound (run/robust_label)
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
import math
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
    HAND_QPOS_KEYS,
    LABEL_KEYS,
    OBJECT_FLOATS,
    OPTIONAL_LABEL_KEYS,
    GraspSet,
    ObjectInfo,
    _as_label,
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
    if g.hand is not None:  # a hand's file only: parallel-jaw files are unchanged
        write_hand_block(f, g.hand, **opts)
    run = f.create_group("run")
    for key, value in g.run.items():
        if value is None:
            continue
        if key == "augmentation":
            value = np.asarray(value, dtype=np.float64).reshape(3, 3)
        run.attrs[key] = _attr_value(key, value)


def write_hand_block(f: Any, hand: Mapping[str, Any], **opts: Any) -> None:
    """Write a hand's block (``grasps/hand/*``, ``hand/joint_names``, ``hand/synergy_names``;
    docs/file-format.md, "Hands") into the open h5py file ``f`` (``opts``: dataset options)."""
    import h5py

    for key in ("synergy",) + HAND_QPOS_KEYS + ("rest_transforms",):
        if key in hand:
            f.create_dataset(f"grasps/hand/{key}", data=hand[key], **opts)
    str_dt = h5py.string_dtype("utf-8")
    f.create_dataset("hand/joint_names", data=list(hand["joint_names"]), dtype=str_dt)
    f.create_dataset("hand/synergy_names", data=list(hand["synergy_names"]), dtype=str_dt)


def write_grasp_file(
    path: str | os.PathLike,
    grasps: GraspSet,
    *,
    mesh_path: str | os.PathLike | None = None,
    compression: str | None = "gzip",
    check: bool = True,
    fsync: bool = True,
) -> Path:
    """Write ``grasps`` to ``path`` atomically; return the path.

    ``mesh_path`` (absolute, or relative to the current directory), when given, sets ``object/file``
    to that mesh's path relative to the grasp file. ``run`` must hold :data:`REQUIRED_RUN_KEYS`
    (``code_version`` is filled in when missing). With ``check``, values are checked first
    (:meth:`GraspSet.check`). The data go to a temporary file in the same folder, which is fsynced
    and then renamed over ``path``: readers see the old file or the new one, never a partial one.
    ``fsync=False`` leaves the flush to the caller (a staged output syncs once when complete).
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
    with atomic_path(path, fsync=fsync) as tmp:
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


class _H5:
    """h5py's low-level modules and the per-process constants of the fast reader (loaded on first use).

    Reading a grasp file through h5py's high-level objects costs ~30 us of Python per key and per
    attribute (about 50 of them in a file), ten times the data of a typical file; the reader below
    makes the same calls through ``h5py.h5d``/``h5a`` directly, reads every group's member list once
    instead of testing each key, and falls back to the high-level objects for any type it does not
    handle itself (so the values are the same as ``Dataset[()]`` and ``AttributeManager`` give).
    """

    mods: Any = None
    mtypes: dict[Any, Any] = {}
    fapl: Any = None
    dapl: Any = None
    vlen: Any = None
    inflate: Any = None  # inflate(zlib stream, its inflated size) -> bytes-like; None: HDF5 inflates
    filters: dict[tuple[int, ...], bool] = {}  # filter pipelines _read_chunks handles -> shuffled or not

    @classmethod
    def get(cls) -> Any:
        if cls.mods is None:
            import h5py
            from h5py import h5a, h5d, h5f, h5g, h5p, h5s, h5t

            cls.vlen = h5py.string_dtype("utf-8")
            fapl = h5p.create(h5p.FILE_ACCESS)
            fapl.set_fclose_degree(h5f.CLOSE_STRONG)  # closing the file closes whatever is still open in it
            cls.fapl = fapl
            # no chunk cache: each chunk is read once, and HDF5 2's default cache (thousands of
            # slots, zeroed on every dataset open) costs more than a small file's data
            dapl = h5p.create(h5p.DATASET_ACCESS)
            dapl.set_chunk_cache(1, 0, 1.0)
            cls.dapl = dapl
            cls.inflate = _inflater()
            from h5py import h5z

            cls.filters = {(h5z.FILTER_SHUFFLE, h5z.FILTER_DEFLATE): True, (h5z.FILTER_DEFLATE,): False}
            cls.mods = (h5py, h5a, h5d, h5f, h5g, h5p, h5s, h5t)
        return cls.mods

    @classmethod
    def mtype(cls, dtype: np.dtype) -> Any:
        """The HDF5 memory type h5py reads ``dtype`` with (``h5t.py_create``), made once per dtype."""
        t = cls.mtypes.get(dtype)
        if t is None:
            t = cls.mtypes[dtype] = cls.mods[7].py_create(dtype)
        return t


def _members(gid: Any) -> dict[str, int]:
    """{name: object type (h5g.DATASET, h5g.GROUP, ...)} of a group, in name order."""
    return {gid.get_objname_by_idx(i).decode("utf-8", "surrogateescape"): gid.get_objtype_by_idx(i)
            for i in range(gid.get_num_objs())}


def _inflater() -> Any:
    """``inflate(data, size)``: a zlib stream's ``size`` bytes, by libdeflate (the ``deflate``
    package), which inflates HDF5's deflate chunks in about half zlib's time; None without it
    (HDF5 then reads every chunk: with zlib, reading them here would cost more than it saves)."""
    try:
        from deflate import zlib_decompress
    except ImportError:
        return None
    return zlib_decompress


#: Datasets of at least this many bytes are read by :func:`_read_chunks`; HDF5 reads a smaller one
#: (a label: one chunk) in less time than the calls that find its chunks cost.
_DIRECT_BYTES = 32768


def _read_dataset(loc: Any, name: str, image: Any = None) -> Any:
    """What ``h5py.Dataset[()]`` gives for the dataset ``name`` under ``loc`` (a numpy array or scalar,
    bytes for a string); KeyError when absent or not a dataset. ``image``: a callable giving the
    file's bytes, for reading its deflate chunks directly (:func:`_read_chunks`)."""
    h5py, _, h5d, _, _, _, h5s, h5t = _H5.get()
    d = h5d.open(loc, name.encode(), _H5.dapl)
    tid = d.get_type()
    space = d.get_space()
    kind = space.get_simple_extent_type()
    if kind not in (h5s.SIMPLE, h5s.SCALAR) or not isinstance(tid, (h5t.TypeIntegerID, h5t.TypeFloatID,
                                                                    h5t.TypeStringID)):
        return h5py.Dataset(d)[()]  # anything unusual: h5py's own reading
    dtype = tid.dtype
    shape = space.shape
    big = kind == h5s.SIMPLE and math.prod(shape) * dtype.itemsize >= _DIRECT_BYTES
    if (big and image is not None and _H5.inflate is not None and not isinstance(tid, h5t.TypeStringID)
            and _H5.mtype(dtype).equal(tid)):  # the file's bytes are the numbers of ``dtype``, as they are
        arr = _read_chunks(d, dtype, shape, image)
        if arr is not None:
            return arr
    arr = np.empty(shape, dtype)
    if arr.size:
        d.read(h5s.ALL, h5s.ALL, arr, _H5.mtype(dtype))
    return arr[()] if kind == h5s.SCALAR else arr


def _read_chunks(d: Any, dtype: np.dtype, shape: tuple, image: Any) -> np.ndarray | None:
    """A chunked dataset's value inflated and un-shuffled here from the file's bytes, or None (the
    caller then lets HDF5 read it) unless every chunk is stored, whole, through deflate with or
    without the shuffle filter before it (what :func:`write_grasp_file` writes).

    HDF5 reads a chunk through its filter pipeline at a cost of its own about equal to the
    inflating itself; here every chunk is sliced from the bytes (its address from ``H5Dchunk_iter``)
    and inflated (:func:`_inflater`), and one numpy copy puts every chunk's bytes in place (the
    shuffle filter stores byte ``j`` of every element, then byte ``j + 1``). The values are the
    same bytes as HDF5's.
    """
    cpl = d.get_create_plist()
    if cpl.get_layout() != _H5.mods[2].CHUNKED:
        return None
    shuffled = _H5.filters.get(tuple(cpl.get_filter(i)[0] for i in range(cpl.get_nfilters())))
    if shuffled is None:
        return None
    chunk = cpl.get_chunk()
    size, nd = dtype.itemsize, len(shape)
    grid = tuple(-(-s // c) for s, c in zip(shape, chunk))
    padded = tuple(g * c for g, c in zip(grid, chunk))
    if not math.prod(shape):
        return np.empty(shape, dtype)
    infos: list[Any] = []
    d.chunk_iter(infos.append)
    if len(infos) != math.prod(grid) or any(i.filter_mask for i in infos):
        return None  # chunks never written (fill values) or a filter skipped: HDF5 knows what they hold
    infos.sort(key=lambda i: i.chunk_offset)  # C order of the chunk grid
    buf, whole, inflate = image(), math.prod(chunk) * size, _H5.inflate
    try:
        parts = [inflate(buf[i.byte_offset:i.byte_offset + i.size], whole) for i in infos]
    except Exception:  # noqa: BLE001 -- any failure to inflate: HDF5 reads it, or names the error
        return None
    if any(len(x) != whole for x in parts):
        return None
    src = np.frombuffer(b"".join(parts) if len(parts) > 1 else parts[0], np.uint8)
    if shuffled:  # per chunk: the byte planes, then the elements in C order
        src = src.reshape(grid + (size,) + chunk).transpose(
            [x for k in range(nd) for x in (k, nd + 1 + k)] + [nd])
    else:
        src = src.reshape(grid + chunk + (size,)).transpose([x for k in range(nd) for x in (k, nd + k)] + [2 * nd])
    out = np.empty(padded, dtype)
    out.view(np.uint8).reshape(tuple(x for g, c in zip(grid, chunk) for x in (g, c)) + (size,))[...] = src
    if padded[1:] != shape[1:]:
        return np.ascontiguousarray(out[tuple(slice(0, s) for s in shape)])
    return out[:shape[0]] if padded[0] != shape[0] else out


def _scalar_dtype(tid: Any) -> np.dtype | None:
    """The numpy dtype of a plain little-endian int/float or variable-length string type, else None
    (the caller then lets h5py read the value)."""
    h5t = _H5.mods[7]
    if isinstance(tid, h5t.TypeStringID):
        return _H5.vlen if tid.is_variable_str() else None
    if isinstance(tid, (h5t.TypeIntegerID, h5t.TypeFloatID)) and tid.get_order() == h5t.ORDER_LE:
        return tid.dtype
    return None


def _read_attrs(gid: Any) -> dict[str, Any]:
    """A group's attributes as ``AttributeManager.items()`` gives them (vlen strings as str,
    scalars as numpy scalars), in the same order."""
    h5py, h5a, _, _, _, h5p, h5s, _ = _H5.get()
    names: list[bytes] = []
    cpl = gid.get_create_plist()
    tracked = cpl.get_attr_creation_order() & h5p.CRT_ORDER_TRACKED
    cpl.close()
    h5a.iterate(gid, lambda n, *a: names.append(n), index_type=h5py.h5.INDEX_CRT_ORDER if tracked else h5py.h5.INDEX_NAME)
    out: dict[str, Any] = {}
    slow = None
    scalar = h5s.SCALAR
    for n in names:
        key = n.decode("utf-8", "surrogateescape")
        a = h5a.open(gid, n)
        dtype = _scalar_dtype(a.get_type())
        if dtype is None or a.get_space().get_simple_extent_type() != scalar:
            if slow is None:
                slow = h5py.AttributeManager(h5py.Group(gid))
            out[key] = slow[key]  # arrays, empty, compound, big-endian attributes: h5py's own reading
            continue
        arr = np.zeros((), dtype)
        a.read(arr, mtype=_H5.mtype(dtype))
        v = arr[()]
        if dtype is _H5.vlen:  # a variable-length string: str, as h5py gives it
            v = v.decode("utf-8", "surrogateescape") if isinstance(v, bytes) else v
        out[key] = v
    return out


class _Reader:
    """Checked access to one open grasp file (h5py's low-level API, see :class:`_H5`): every missing
    key or wrong shape is a DatasetError naming the file and the key."""

    def __init__(self, fid: Any, path: Path, image: bytes | None = None) -> None:
        self.fid, self.p = fid, path
        self.n = 0
        self._groups: dict[str, Any] = {}
        self._lists: dict[str, dict[str, int]] = {}
        self._bytes = memoryview(image) if image is not None else None

    def image(self) -> memoryview:
        """The file's bytes (read on first use: only files with deflate chunks need them)."""
        if self._bytes is None:
            with open(self.p, "rb") as fh:
                self._bytes = memoryview(fh.read())
        return self._bytes

    def group(self, name: str) -> Any:
        """The open group ``name`` (KeyError when absent or not a group)."""
        g = self._groups.get(name)
        if g is None:
            h5g = _H5.get()[4]
            try:
                g = self._groups[name] = h5g.open(self.fid, name.encode())
            except ValueError as exc:  # h5py's error for a missing group
                raise KeyError(name) from exc
        return g

    def members(self, name: str) -> dict[str, int]:
        """The members of group ``name`` ({} when it is absent)."""
        m = self._lists.get(name)
        if m is None:
            try:
                m = _members(self.group(name))
            except KeyError:
                m = {}
            self._lists[name] = m
        return m

    def has(self, key: str) -> bool:
        folder, _, leaf = key.rpartition("/")
        return leaf in self.members(folder or "/")

    def need(self, key: str) -> Any:
        """The value of dataset ``key``."""
        try:
            return _read_dataset(self.fid, key, self.image)
        except KeyError as exc:
            if "not a dataset" in str(exc):
                raise DatasetError(f"{self.p}: {key!r} is not a dataset") from None
            hint = ""
            if key.startswith(_OURS) and self.has(_FLEX):
                hint = " (an ACRONYM file? import it with `qdgset import-acronym`)"
            raise DatasetError(f"{self.p}: missing {key!r}{hint}") from None

    def need_str(self, key: str) -> str:
        return _as_str(self.need(key))

    def rows(self, key: str, ndim: int = 1) -> np.ndarray:
        a = np.asarray(self.need(key))
        if a.ndim != ndim or a.shape[0] != self.n:
            raise DatasetError(f"{self.p}: {key!r} has shape {a.shape}, expected {self.n} rows")
        return a

    def transforms(self) -> np.ndarray:
        t = np.asarray(self.need("grasps/transforms"), dtype=np.float64)
        if t.ndim != 3 or t.shape[1:] != (4, 4):
            raise DatasetError(f"{self.p}: grasps/transforms has shape {t.shape}, expected (N,4,4)")
        self.n = t.shape[0]
        return t

    def labels(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """(qdgset labels, extra label sets) by key."""
        ours = self.members(_OURS)
        labels = {k: self.rows(f"{_OURS}/{k}") for k in LABEL_KEYS}
        for k in OPTIONAL_LABEL_KEYS:
            if k in ours:
                labels[k] = self.rows(f"{_OURS}/{k}")
        extra_q: dict[str, np.ndarray] = {}
        self._extra_qualities("", extra_q)
        return labels, extra_q

    def _extra_qualities(self, rel: str, out: dict[str, np.ndarray]) -> None:
        """Every dataset under ``grasps/qualities`` but ours and flex's, depth first in name order
        (the order ``visititems`` gives)."""
        h5g = _H5.get()[4]
        folder = f"{_QUAL}/{rel}".rstrip("/")
        if rel == "" and _QUAL not in self._lists:
            try:
                self.group(_QUAL)
            except KeyError:
                raise DatasetError(f"{self.p}: missing {_QUAL!r}") from None
        for name, kind in self.members(folder).items():
            sub = f"{rel}{name}"
            if kind == h5g.GROUP:
                self._extra_qualities(sub + "/", out)
            elif kind == h5g.DATASET and not sub.startswith("qdgset/") and sub != "flex/object_in_gripper":
                out[sub] = self.rows(f"{_QUAL}/{sub}")

    def object_info(self) -> ObjectInfo:
        h5g = _H5.get()[4]
        kw: dict[str, Any] = {"file": _as_str(self.need("object/file"))}
        for key in OBJECT_FLOATS:
            kw[key] = float(np.asarray(self.need(f"object/{key}")).reshape(-1)[0])
        com = np.asarray(self.need("object/com"), dtype=np.float64).reshape(-1)
        if com.shape != (3,):
            raise DatasetError(f"{self.p}: object/com has {com.size} components, expected 3")
        kw["com"] = com
        extra: dict[str, Any] = {}
        members = self.members("object")
        for key, kind in members.items():
            if key in ("file", "com", "name", "sha256") + OBJECT_FLOATS or kind != h5g.DATASET:
                continue
            v = _read_dataset(self.fid, f"object/{key}")
            extra[key] = _as_str(v) if isinstance(v, (bytes, str)) else np.asarray(v)
        for key in ("name", "sha256"):
            if key in members:
                kw[key] = _as_str(_read_dataset(self.fid, f"object/{key}"))
        return ObjectInfo(**kw, extra=extra)

    def hand(self) -> dict[str, Any]:
        """A hand's block (``grasps/hand/*``, ``hand/joint_names``, ``hand/synergy_names``)."""
        out: dict[str, Any] = {"synergy": self.rows("grasps/hand/synergy")}
        for k in HAND_QPOS_KEYS:
            out[k] = self.rows(f"grasps/hand/{k}", 2)
        if self.has("grasps/hand/rest_transforms"):
            out["rest_transforms"] = self.rows("grasps/hand/rest_transforms", 3)
        for k in ("joint_names", "synergy_names"):
            out[k] = [_as_str(x) for x in np.asarray(self.need(f"hand/{k}")).reshape(-1)]
        return out

    def gripper(self) -> tuple[str, Any]:
        """(gripper/type, gripper/configuration: a width in m, an array or a JSON string)."""
        gripper_type = _as_str(self.need("gripper/type"))
        cfg_v = self.need("gripper/configuration")
        if isinstance(cfg_v, (bytes, str)):
            return gripper_type, _as_str(cfg_v)
        cfg_a = np.asarray(cfg_v, dtype=np.float64)
        return gripper_type, float(cfg_a) if cfg_a.ndim == 0 else cfg_a

    def run(self) -> dict[str, Any]:
        try:
            gid = self.group("run")
        except KeyError:
            raise DatasetError(f"{self.p}: missing group 'run'") from None
        run = normalize_run({k: _py(v) for k, v in _read_attrs(gid).items()})
        missing = [k for k in REQUIRED_RUN_KEYS if k not in run]
        if missing:
            raise DatasetError(f"{self.p}: run attributes {missing} are missing")
        return run


def _as_str(v: Any) -> str:
    """A string dataset's value (what :func:`read_str` makes of ``Dataset[()]``)."""
    if isinstance(v, np.ndarray):
        v = v.reshape(-1)[0] if v.size else b""
    return v.decode("utf-8") if isinstance(v, (bytes, np.bytes_)) else str(v)


def open_fid(path: str | os.PathLike, image: bytes | None = None) -> Any:
    """A low-level h5py FileID of a grasp file, read-only (from ``image``, the file's bytes, where
    given: then the file is not read again); missing and corrupt files are DatasetErrors."""
    _, _, _, h5f, _, _, _, _ = _H5.get()
    p = Path(path)
    try:
        if image is not None:
            return h5f.open_file_image(image)
        return h5f.open(os.fsencode(p), h5f.ACC_RDONLY, fapl=_H5.fapl)
    except (OSError, ValueError) as exc:  # ValueError: an image HDF5 cannot open
        if image is None and not p.exists():
            raise DatasetError(f"{p}: no such grasp file") from None
        if image is None and p.is_dir():
            raise DatasetError(f"{p}: is a directory, not a grasp file") from None
        raise DatasetError(f"{p}: not a readable HDF5 file (truncated or corrupt?): {exc}") from exc


def read_grasp_file(path: str | os.PathLike, *, check: bool = True, image: bytes | None = None,
                    genomes: bool = True) -> GraspSet:
    """Read and validate a qdgset grasp file; raise DatasetError naming the file and the problem.

    Checks that every fixed key is present with consistent shapes; with ``check`` also the values
    (:meth:`GraspSet.check`). ACRONYM files without qdgset labels are refused (use
    :func:`qdgset.dataset.acronym.read_acronym_file` or ``qdgset import-acronym``). ``run`` holds
    the run record's keys (older files' keys read as aliases, :func:`normalize_run`). ``image``:
    the file's bytes, already read (a merge hashes them first), parsed in memory. ``genomes=False``
    leaves ``grasps/genomes`` unread (None; the exports do not carry them).
    """
    p = Path(path)
    fid = open_fid(p, image)
    try:
        try:
            r = _Reader(fid, p, image)
            transforms = r.transforms()
            flex = r.rows(_FLEX)
            labels, extra_q = r.labels()
            descriptors = r.rows("grasps/descriptors", 2)
            genome_rows = r.rows("grasps/genomes", 2) if genomes and r.has("grasps/genomes") else None
            obj = r.object_info()
            gripper_type, cfg = r.gripper()
            hand = r.hand() if r.has("grasps/hand/synergy") else None
            run = r.run()
        finally:
            r._groups.clear()
            fid.close()
    except DatasetError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise DatasetError(f"{p}: corrupt grasp file ({type(exc).__name__}: {exc})") from exc
    try:
        g = GraspSet(transforms=transforms, labels=labels, obj=obj, run=run, descriptors=descriptors, genomes=genome_rows,
                     gripper_type=gripper_type, gripper_configuration=cfg, extra_qualities=extra_q, path=p,
                     hand=hand)
    except ValueError as exc:
        raise DatasetError(f"{p}: {exc}") from exc
    if not np.array_equal(flex.astype(np.int64), g.labels["robust"].astype(np.int64)):
        raise DatasetError(f"{p}: {_FLEX} differs from {_OURS}/robust (they must be equal)")
    if check:
        g.check(name=str(p))
    return g


def read_grasp_arrays(path: str | os.PathLike) -> dict[str, Any]:
    """The arrays a training loop reads from a grasp file, and nothing else: ``transforms`` (N,4,4),
    ``descriptors`` (N,3), ``labels`` ({key: (N,)} in the label dtypes: the six labels and the
    optional ones present), ``mesh_file`` (absolute path, from ``object/file``), ``scale``, ``mass``.

    Shapes are checked (DatasetError naming the file and the key) but not values: this is the
    iterator's reader (:mod:`qdgset.dataset.iterate`); :func:`read_grasp_file` checks everything.
    """
    p = Path(path)
    fid = open_fid(p)
    try:
        try:
            r = _Reader(fid, p)
            t = r.transforms()
            ours = r.members(_OURS)
            labels = {k: _as_label(k, r.rows(f"{_OURS}/{k}"), r.n) for k in LABEL_KEYS}
            for k in OPTIONAL_LABEL_KEYS:
                if k in ours:
                    labels[k] = _as_label(k, r.rows(f"{_OURS}/{k}"), r.n)
            d = np.asarray(r.rows("grasps/descriptors", 2), dtype=np.float64)
            rel = r.need_str("object/file")
            scale = float(np.asarray(r.need("object/scale")).reshape(-1)[0])
            mass = float(np.asarray(r.need("object/mass")).reshape(-1)[0])
        finally:
            r._groups.clear()
            fid.close()
    except DatasetError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise DatasetError(f"{p}: corrupt grasp file ({type(exc).__name__}: {exc})") from exc
    mesh = Path(rel.replace(os.sep, "/"))
    if not mesh.is_absolute():  # relative to the folder of the file the grasp file's path leads to
        mesh = Path(os.path.realpath(os.path.join(os.path.dirname(os.path.realpath(p)), mesh)))
    return {"transforms": t, "descriptors": d, "labels": labels, "mesh_file": mesh, "scale": scale, "mass": mass}


def read_object_file(path: str | os.PathLike, *, image: bytes | None = None) -> str:
    """Only ``object/file`` of a grasp file (the mesh path relative to the file's folder)."""
    p = Path(path)
    fid = open_fid(p, image)
    try:
        try:
            return _Reader(fid, p).need_str("object/file")
        finally:
            fid.close()
    except DatasetError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise DatasetError(f"{p}: corrupt grasp file ({type(exc).__name__}: {exc})") from exc


def read_run_attrs(path: str | os.PathLike) -> dict[str, Any]:
    """Only the ``run/`` attributes of a grasp file (cheap; for catalogs and provenance checks)."""
    p = Path(path)
    fid = open_fid(p)
    try:
        try:
            gid = _H5.get()[4].open(fid, b"run")
        except (KeyError, ValueError):
            raise DatasetError(f"{p}: missing group 'run'") from None
        try:
            return normalize_run({k: _py(v) for k, v in _read_attrs(gid).items()})
        finally:
            del gid
            fid.close()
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
