"""What the report, the viewer and ``show-grasp`` read from a dataset folder or a grasp file.

The report needs per-object numbers (catalog counts, sizes, rescale factors, lineage), each
object's quality levels (and hold estimate levels, where recorded), search history and transferred grasps, and, for a sample of objects, the
wrist positions of the archive maps. All but the sample come from the catalog: its rows and the
per-object summaries written with them (``summary_json``, :mod:`qdgset.dataset.summary`), so a
40,000-object dataset is drawn without opening its grasp files (docs/scale.md). Rows without a
summary (catalogs of older versions) are read from their grasp files, straight from the fixed HDF5
layout (docs/file-format.md), and a broken file only costs the report one object (listed as a
warning) instead of the whole page.
"""

from __future__ import annotations

import functools
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from qdgset.dataset.catalog import ObjectRecord, open_catalog
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.folder import mesh_size
from qdgset.dataset.graspfile import GraspSet, read_grasp_file
from qdgset.dataset.summary import QUALITY_EDGES, hold_summary, quality_summary, run_transferred
from qdgset.dataset.summary import transfer_carried_over as transfer_carried_over  # re-exported: its old home
from qdgset.report.history import SEARCHED, History, LogIndex, find_history, from_columns
from qdgset.report.shape import FrameGlyph, GraspShapes, file_spec

_OURS = "grasps/qualities/qdgset"

#: The [0, 1] labels of the successes whose distributions the report draws (keys of the per-object
#: summary): the DR quality, and the hold estimate (``hold_estimate``, where the files carry it).
Label = Literal["quality", "hold"]
LABELS: tuple[Label, ...] = ("quality", "hold")

#: Keys of a catalog row's ``extra`` (or the catalog meta) that record an isotropic rescale factor.
RESCALE_FACTOR_KEYS = ("rescale_factor", "size_factor", "rescale")
#: Keys recording the size before rescaling directly (m).
SIZE_BEFORE_KEYS = ("size_before", "size_before_rescale", "original_size")


@dataclass
class ObjectStats:
    """One object of a dataset as the report sees it."""

    record: ObjectRecord
    grasp_path: Path | None = None
    # measured DR qualities of the successes (NaN dropped): distinct levels and their counts, or,
    # for an object with many distinct values, counts on QUALITY_EDGES (hist) with n and sum
    quality_levels: np.ndarray = field(default_factory=lambda: np.zeros(0))
    quality_counts: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    quality_hist: np.ndarray | None = None
    quality_sum: float = 0.0
    # the same for the hold estimates of the successes (posterior means, NaN dropped); none where the
    # file carries no hold_estimate
    hold_levels: np.ndarray = field(default_factory=lambda: np.zeros(0))
    hold_counts: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    hold_hist: np.ndarray | None = None
    hold_sum: float = 0.0
    hold_unknown: bool = False  # its catalog summary predates hold estimates (version 1): none read
    size_after: float | None = None  # bounding-box diagonal (m) of the mesh the grasps refer to
    size_before: float | None = None  # before rescaling, where a factor is recorded
    rescale_factor: float | None = None
    transfer_successes: int | None = None  # successes among the transferred (bootstrap) grasps
    history: History | None = None
    error: str | None = None  # why the grasp file could not be read

    @property
    def name(self) -> str:
        return self.record.name

    def levels(self, label: Label = "quality") -> tuple[np.ndarray, np.ndarray, np.ndarray | None, float]:
        """(levels, counts, histogram or None, sum) of a label's measured values over the successes."""
        return (getattr(self, f"{label}_levels"), getattr(self, f"{label}_counts"), getattr(self, f"{label}_hist"),
                getattr(self, f"{label}_sum"))

    def label_n(self, label: Label = "quality") -> int:
        """Measured values of a label over the successes."""
        _lv, counts, hist, _s = self.levels(label)
        return int(counts.sum()) if hist is None else int(hist.sum())

    def values(self, label: Label = "quality") -> np.ndarray:
        """A label's measured values as one array (levels repeated; bin centres for a histogram)."""
        lv, counts, hist, _s = self.levels(label)
        if hist is not None:
            return np.repeat((QUALITY_EDGES[:-1] + QUALITY_EDGES[1:]) / 2, hist)
        return np.repeat(lv, counts)

    @property
    def quality_n(self) -> int:
        """Measured qualities of the successes."""
        return self.label_n("quality")

    @property
    def hold_n(self) -> int:
        """Measured hold estimates of the successes."""
        return self.label_n("hold")

    @property
    def quality(self) -> np.ndarray:
        """The measured qualities as one array (levels repeated; bin centres for a histogram)."""
        return self.values("quality")

    def set_quality(self, summary: dict[str, Any], label: Label = "quality") -> None:
        """Take the ``quality`` (or, with ``label="hold"``, the ``hold``) part of a per-object summary
        (:func:`qdgset.dataset.summary.quality_summary`)."""
        if "hist" in summary:
            setattr(self, f"{label}_hist", np.asarray(summary["hist"], dtype=np.int64))
            setattr(self, f"{label}_sum", float(summary.get("sum", 0.0)))
        else:
            lv = np.asarray(summary.get("levels", []), dtype=float)
            counts = np.asarray(summary.get("counts", []), dtype=np.int64)
            setattr(self, f"{label}_hist", None)
            setattr(self, f"{label}_levels", lv)
            setattr(self, f"{label}_counts", counts)
            setattr(self, f"{label}_sum", float(np.dot(lv, counts)))

    @property
    def source(self) -> str:
        return self.record.source or "(no source)"

    @property
    def augmented(self) -> bool:
        return self.record.core_object is not None

    @property
    def kind(self) -> str:
        return "augmented" if self.augmented else "core"

    @property
    def done(self) -> bool:
        return self.record.status == "done"


@dataclass
class DatasetSummary:
    """A dataset's objects, catalog meta and the warnings met while reading it."""

    root: Path
    objects: list[ObjectStats]
    meta: dict[str, str]
    summary_rows: list[dict[str, Any]]
    warnings: list[str] = field(default_factory=list)
    history_searched: list[str] = field(default_factory=list)
    run_summary: dict[str, Any] | None = None  # the generating run's run_summary.json, where present

    def done(self) -> list[ObjectStats]:
        return [o for o in self.objects if o.done]

    def sources(self) -> list[str]:
        return sorted({o.source for o in self.objects})

    def by_name(self) -> dict[str, ObjectStats]:
        return {o.name: o for o in self.objects}


def _finite(x: Any) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) and v > 0 else None


def _meta_rescale(meta: dict[str, str]) -> tuple[dict[str, float], dict[str, float]]:
    """Per-object factors and sizes-before from catalog meta ``rescale`` (RescaleResult.to_dict(),
    a list of them, or ``{name: factor}``)."""
    factors: dict[str, float] = {}
    before: dict[str, float] = {}
    for key in ("rescale", "rescaling", "rescale_factors"):
        text = meta.get(key)
        if not text:
            continue
        try:
            data = json.loads(text)
        except ValueError:
            continue
        blocks = data if isinstance(data, list) else [data]
        for b in blocks:
            if not isinstance(b, dict):
                continue
            if isinstance(b.get("objects"), list):
                for o in b["objects"]:
                    if not isinstance(o, dict) or "name" not in o:
                        continue
                    f = _finite(o.get("factor"))
                    if f is not None:
                        factors[str(o["name"])] = f
                    s = _finite(o.get("size_before"))
                    if s is not None:
                        before[str(o["name"])] = s
            else:
                for name, f in b.items():
                    v = _finite(f)
                    if v is not None:
                        factors[str(name)] = v
    return factors, before


def _rescale_of(rec: ObjectRecord, meta_factors: dict[str, float], meta_before: dict[str, float]) -> tuple[float | None, float | None]:
    """(factor, size_before) recorded for an object, or (None, None)."""
    extra = {}
    try:
        extra = rec.extra
    except ValueError:
        pass
    factor = None
    for k in RESCALE_FACTOR_KEYS:
        v = extra.get(k)
        if isinstance(v, dict):
            v = v.get("factor")
        factor = _finite(v)
        if factor is not None:
            break
    before = None
    for k in SIZE_BEFORE_KEYS:
        before = _finite(extra.get(k))
        if before is not None:
            break
    if factor is None:
        factor = meta_factors.get(rec.name)
    if before is None:
        before = meta_before.get(rec.name)
    if factor is None and before is None and rec.scale is not None and abs(float(rec.scale) - 1.0) > 1e-9:
        # ACRONYM-style: the stored mesh is the raw one and `scale` maps it into the grasps' frame.
        factor = float(rec.scale)
    return factor, before


def _read_labels(path: Path) -> tuple[dict[str, Any], dict[str, Any] | None, int | None, dict[str, Any]]:
    """(quality summary of the measured successes, hold summary or None where the file has no
    ``hold_estimate``, transferred successes if recorded, run attributes)."""
    import h5py

    with h5py.File(path, "r") as f:
        success = np.asarray(f[f"{_OURS}/success"][()]).astype(bool)
        quality = np.asarray(f[f"{_OURS}/quality"][()], dtype=float)
        if quality.shape != success.shape:
            raise DatasetError(f"{path}: quality and success have different lengths")
        q = quality_summary(quality, success)
        labels = {"success": success}
        if f"{_OURS}/hold_estimate" in f:
            labels["hold_estimate"] = np.asarray(f[f"{_OURS}/hold_estimate"][()], dtype=float)
            if labels["hold_estimate"].shape != success.shape:
                raise DatasetError(f"{path}: hold_estimate and success have different lengths")
        hold = hold_summary(labels)
        run = {k: _py(v) for k, v in f["run"].attrs.items()} if "run" in f else {}
        transferred = None
        for key in ("bootstrap", "transferred"):
            p = f"{_OURS}/{key}"
            if p in f:
                mark = np.asarray(f[p][()]).astype(bool)
                if mark.shape == success.shape:
                    transferred = int((mark & success).sum())
                break
    if transferred is None:
        transferred = run_transferred(run)
    return q, hold, transferred, run


def recorded_transfer_threshold(s: "DatasetSummary") -> int | None:
    """The transfer threshold the generating run used (the catalog's task settings), when one is recorded."""
    from collections import Counter

    seen: Counter = Counter()
    for o in s.objects:
        try:
            extra = o.record.extra
            t = o.record.task.get("transfer_threshold")
        except ValueError:
            continue
        if t is None:
            t = extra.get("transfer_threshold")  # catalogs written before the task column
        if t is None and isinstance(extra.get("transfer"), dict):
            t = extra["transfer"].get("threshold")
        if isinstance(t, (int, float)) and t >= 1:
            seen[int(t)] += 1
    return seen.most_common(1)[0][0] if seen else None


def _py(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.generic):
        return v.item()
    return v


def collect(dataset_dir: str | os.PathLike, *, read_files: bool = True) -> DatasetSummary:
    """Everything the report shows about a dataset, from its catalog and grasp files."""
    root = Path(dataset_dir)
    with open_catalog(root) as cat:
        records = cat.objects()
        meta = cat.meta()
        rows = cat.summary()
        grasp_paths = {r.name: (cat.absolute(r.grasp_file) if r.grasp_file else None) for r in records}
        mesh_paths = {r.name: cat.absolute(r.mesh_file) for r in records}
    meta_factors, meta_before = _meta_rescale(meta)
    out = DatasetSummary(root=root, objects=[], meta=meta, summary_rows=rows, history_searched=list(SEARCHED))
    run_summary = root / "run_summary.json"
    if run_summary.is_file():
        try:
            data = json.loads(run_summary.read_text(encoding="utf-8"))
            out.run_summary = data if isinstance(data, dict) else None
        except (OSError, ValueError) as exc:
            out.warnings.append(f"run_summary.json: unreadable ({exc})")
    logs = LogIndex(root) if read_files else None
    for rec in records:
        o = ObjectStats(record=rec, grasp_path=grasp_paths[rec.name])
        o.size_after = _finite(rec.size)
        if o.size_after is None and mesh_paths[rec.name].exists():
            try:
                o.size_after = mesh_size(mesh_paths[rec.name], rec.scale or 1.0)
            except DatasetError as exc:
                out.warnings.append(f"{rec.name}: {exc}")
        o.rescale_factor, o.size_before = _rescale_of(rec, meta_factors, meta_before)
        if o.size_before is None and o.rescale_factor is not None and o.size_after is not None:
            o.size_before = o.size_after / o.rescale_factor
        if o.rescale_factor is None and o.size_before is not None and o.size_after is not None:
            o.rescale_factor = o.size_after / o.size_before
        try:
            o.transfer_successes = transfer_carried_over(rec.extra.get("transfer"))
        except ValueError:
            pass
        if o.done and read_files and o.grasp_path is not None:
            _object_labels(o, rec, logs, out)
        out.objects.append(o)
    return out


def _object_labels(o: ObjectStats, rec: ObjectRecord, logs: LogIndex | None, out: DatasetSummary) -> None:
    """An object's qualities, hold estimates, transferred grasps and history: from its catalog
    summary where the row has one, else from its grasp file (a broken file becomes a warning). A
    summary of version 1 has no hold estimates whatever the file holds: the object is marked
    ``hold_unknown`` rather than its file opened (the report stays catalog-only, docs/scale.md)."""
    try:
        summary = rec.summary
    except ValueError:
        summary = None
    if summary is not None and isinstance(summary.get("quality"), dict):
        o.set_quality(summary["quality"])
        if isinstance(summary.get("hold"), dict):
            o.set_quality(summary["hold"], "hold")
        elif _version(summary) < 2:
            o.hold_unknown = True
        if o.transfer_successes is None:
            o.transfer_successes = summary.get("transferred")
        cols = summary.get("history")
        where = f"{Path(rec.grasp_file or rec.name).name}:run/history (catalog summary)"
        o.history = from_columns(cols, where) if isinstance(cols, dict) else None
        if o.history is None and logs is not None:
            o.history = logs.history(rec.name)
        return
    run: dict[str, Any] = {}
    try:
        q, hold, transferred, run = _read_labels(o.grasp_path)
        o.set_quality(q)
        if hold is not None:
            o.set_quality(hold, "hold")
        if o.transfer_successes is None:
            o.transfer_successes = transferred
    except Exception as exc:  # noqa: BLE001 - any unreadable file becomes a warning
        o.error = f"{type(exc).__name__}: {exc}"
        out.warnings.append(f"{rec.name}: cannot read {o.grasp_path.name} ({o.error})")
    o.history = find_history(logs, rec.name, o.grasp_path if o.error is None else None, run)


def _version(summary: dict[str, Any]) -> int:
    """A per-object summary's version (``v``; 1 where unreadable)."""
    try:
        return int(summary.get("v", 1))
    except (TypeError, ValueError):
        return 1


# --------------------------------------------------------------------------------------------
# One object's grasps and mesh (viewer, show-grasp, archive maps)
# --------------------------------------------------------------------------------------------
@dataclass
class ObjectGrasps:
    """An object's grasps with its mesh, in the grasps' frame (``object/scale`` applied)."""

    name: str
    grasps: GraspSet
    vertices: np.ndarray
    faces: np.ndarray
    record: ObjectRecord | None = None
    #: why the grasps are not drawn as the hand that made them (a hand whose YAML is not found here);
    #: None when they are
    gripper_note: str | None = None
    _shapes: Any = field(default=None, repr=False, compare=False)

    @functools.cached_property
    def gripper(self):
        """The gripper (``run/gripper``; none recorded: the Panda) or the hand (its YAML, from
        ``run/gripper_json``) the grasps were made with; a hand that cannot be loaded here is a
        :class:`~qdgset.report.shape.FrameGlyph` and :attr:`gripper_note` says why. Assign a spec to
        draw another gripper."""
        spec, self.gripper_note = file_spec(self.grasps)
        return spec

    @property
    def shapes(self) -> GraspShapes:
        """What is drawn of each grasp (:class:`~qdgset.report.shape.GraspShapes`), for :attr:`gripper`."""
        spec = self.gripper
        if self._shapes is None or self._shapes.spec is not spec:
            self._shapes = GraspShapes(self.grasps, spec, self.gripper_note if isinstance(spec, FrameGlyph) else None)
        return self._shapes

    @property
    def opening(self) -> float:
        """Opening width of the gripper glyph (m): ``gripper/configuration`` when it is a width."""
        top = self.gripper.max_opening if hasattr(self.gripper, "max_opening") else float("nan")
        cfg = self.grasps.gripper_configuration
        try:
            w = float(cfg)
        except (TypeError, ValueError):
            return top
        return w if 0.0 < w <= top + 1e-9 else top


def load_mesh_arrays(path: Path, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (scaled) and faces of a mesh file (URDFs and scenes flattened to one mesh)."""
    import trimesh

    if not path.exists():
        raise DatasetError(f"{path}: mesh file not found")
    try:
        m = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001 - trimesh raises many kinds
        raise DatasetError(f"{path}: cannot read mesh ({type(exc).__name__}: {exc})") from exc
    v = np.asarray(m.vertices, dtype=float)
    f = np.asarray(m.faces, dtype=np.int64)
    if v.size == 0 or f.size == 0:
        raise DatasetError(f"{path}: mesh has no faces")
    s = float(scale) if scale and math.isfinite(float(scale)) and float(scale) > 0 else 1.0
    return v * s, f


def _did_you_mean(name: str, names: list[str]) -> str:
    import difflib

    close = difflib.get_close_matches(name, names, n=3, cutoff=0.6)
    if close:
        return f"; did you mean {', '.join(close)}?"
    if names:
        shown = ", ".join(names[:8]) + (", ..." if len(names) > 8 else "")
        return f"; objects: {shown}"
    return "; the dataset has no objects"


def load_object(target: str | os.PathLike, name: str | None = None) -> ObjectGrasps:
    """An object's grasps and mesh from a dataset folder and an object name, or from a grasp file.

    Raises :class:`DatasetError` with one clear message for a missing dataset, an unknown object,
    an object without grasps yet, or unreadable files.
    """
    p = Path(target)
    if p.is_file():
        if name is not None:
            raise DatasetError(f"{p} is a grasp file; give OBJECT only with a dataset folder")
        g = read_grasp_file(p)
        v, f = load_mesh_arrays(g.mesh_path(), g.obj.scale)
        return ObjectGrasps(name=g.obj.name or p.stem, grasps=g, vertices=v, faces=f)
    if not p.exists():
        raise DatasetError(f"{p}: no such dataset folder or grasp file")
    if name is None:
        raise DatasetError(f"{p} is a dataset folder; name the OBJECT to show")
    with open_catalog(p) as cat:
        names = [r.name for r in cat.objects()]
        if name not in names:
            raise DatasetError(f"object {name!r} is not in {p}{_did_you_mean(name, names)}")
        rec = cat.get(name)
        if rec.grasp_file is None:
            why = f": {rec.error}" if rec.error else ""
            raise DatasetError(f"object {name!r} has no grasps yet (status {rec.status}{why})")
        gpath = cat.absolute(rec.grasp_file)
    g = read_grasp_file(gpath)
    v, f = load_mesh_arrays(g.mesh_path(), g.obj.scale)
    return ObjectGrasps(name=name, grasps=g, vertices=v, faces=f, record=rec)


def read_descriptors(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, str, float]:
    """(wrist positions, quality, success mask, mesh file, scale) of one grasp file, read quickly."""
    import h5py

    with h5py.File(path, "r") as f:
        d = np.asarray(f["grasps/descriptors"][()], dtype=float)
        if d.ndim != 2 or d.shape[1] != 3:
            d = np.asarray(f["grasps/transforms"][()], dtype=float)[:, :3, 3]
        q = np.asarray(f[f"{_OURS}/quality"][()], dtype=float)
        s = np.asarray(f[f"{_OURS}/success"][()]).astype(bool)
        raw = f["object/file"][()]
        mesh_file = raw.decode() if isinstance(raw, bytes) else str(raw)
        scale = float(np.asarray(f["object/scale"][()]).reshape(-1)[0]) if "object/scale" in f else 1.0
    return d, q, s, mesh_file, scale
