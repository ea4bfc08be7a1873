"""Dataset-to-dataset operations: subset and merge (each writes a new, self-contained dataset folder).

Both stream: one object at a time, in catalog order, each file read once (its bytes hashed, parsed
where it must be, and copied from memory), so memory is bounded by the largest object rather than
the dataset (docs/scale.md). The per-object work (checksums, validation, copies) runs in
``workers`` processes (:mod:`qdgset.dataset.parallel`); the main process alone decides where each
file goes and writes the catalog, in order, so the output is the same whatever the worker count.
The output is built in a hidden partial folder and renamed when complete
(:mod:`qdgset.dataset.staging`): an error, Ctrl-C, SIGTERM or SIGKILL never leaves a dataset that
looks complete, and the next run removes what a killed one left.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.atomic import write_bytes_atomic
from qdgset.dataset.catalog import CATALOG_NAME, Catalog, ObjectRecord, now_iso, open_catalog
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.folder import GRASPS_DIR, MESHES_DIR, VIEWS_DIR, Dataset, mesh_size
from qdgset.dataset.graspfile import (
    GraspSet,
    file_sha256,
    read_grasp_file,
    read_object_file,
    relative_mesh_file,
    write_grasp_file,
)
from qdgset.dataset.parallel import ordered_map, resolve_workers
from qdgset.dataset.runrecord import protocol_settings_key
from qdgset.dataset.staging import check_new_folder, staged_folder, sweep_partials
from qdgset.dataset.summary import summary_json

#: ``progress(objects_done, objects_total, grasps_done)``, called after each object.
ProgressFn = Callable[[int, int, int], None]

__all__ = ["Report", "check_new_folder", "staged_dataset", "subset_dataset", "merge_datasets", "ON_DUPLICATE"]


@dataclass
class Report:
    """What an operation did: objects and grasps written, objects left out and why, notes."""

    out: Path
    objects: int = 0
    grasps: int = 0
    skipped: list[tuple[str, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        out = [f"{self.out}: {self.objects} objects, {self.grasps} grasps"]
        if self.skipped:
            reasons: dict[str, int] = {}
            for _, why in self.skipped:
                reasons[why] = reasons.get(why, 0) + 1
            out.append("left out: " + ", ".join(f"{n} ({why})" for why, n in sorted(reasons.items())))
        out.extend(self.notes)
        return out


@contextmanager
def staged_dataset(out: str | os.PathLike, notes: list[str] | None = None) -> Iterator[Dataset]:
    """A new dataset built in a hidden, locked sibling folder and renamed to ``out`` only when
    complete (:func:`qdgset.dataset.staging.staged_folder`); partial folders of ``out`` left by
    killed runs are removed first (and listed in ``notes``)."""
    for p in sweep_partials(out):
        if notes is not None:
            notes.append(f"removed {p}, a partial output left by a killed run")
    with staged_folder(out) as tmp:
        ds = Dataset.create(tmp)
        try:
            yield ds
        finally:
            ds.close()
    ds.root = Path(out).absolute()


class _Placer:
    """Where each copied file goes in the new dataset (its own relative path where still free)."""

    def __init__(self) -> None:
        self.used: set[str] = set()

    def place(self, preferred: str | None, canonical: str) -> str:
        for cand in (preferred, canonical):
            if cand and cand not in self.used and cand != CATALOG_NAME:
                self.used.add(cand)
                return cand
        stem, suffix = os.path.splitext(canonical)
        i = 1
        while f"{stem}.{i}{suffix}" in self.used:
            i += 1
        self.used.add(f"{stem}.{i}{suffix}")
        return f"{stem}.{i}{suffix}"

    def plan(self, root: Path, rec: ObjectRecord) -> dict[str, str | None]:
        """Destinations of an object's mesh, grasp file and views file (None: not copied)."""
        mesh = self.place(rec.mesh_file, f"{MESHES_DIR}/{rec.name}{Path(rec.mesh_file).suffix}")
        grasp = None
        if rec.status == "done" and rec.grasp_file:
            grasp = self.place(rec.grasp_file, f"{GRASPS_DIR}/{rec.name}.h5")
        views = None
        if rec.views_file and (root / rec.views_file).resolve().is_file():  # camera views travel with the object
            views = self.place(rec.views_file, f"{VIEWS_DIR}/{rec.name}.h5")
        return {"mesh": mesh, "grasp": grasp, "views": views}


# --------------------------------------------------------------------------------------------
# one object (these run in the worker processes; arguments and results are plain data)
# --------------------------------------------------------------------------------------------
@dataclass
class _Source:
    """One object of an input dataset, its files read (each once) and checked."""

    root: Path
    rec: ObjectRecord
    mesh: bytes
    grasp: bytes | None = None
    grasps: GraspSet | None = None
    settings: str | None = None  # canonical JSON of the protocol's settings (run record)

    @property
    def where(self) -> str:
        return f"object {self.rec.name!r} in {self.root}"

    def path(self, rel: str) -> Path:
        return (self.root / rel).resolve()


def _read_source(root: str, rec: ObjectRecord, *, verify: bool = True) -> _Source:
    """Read an object's mesh and grasp file bytes, checking them against the catalog's checksums."""
    src = _Source(Path(root), rec, b"")
    mesh = src.path(rec.mesh_file)
    if not mesh.is_file():
        raise DatasetError(f"{src.where}: mesh {rec.mesh_file} is missing")
    src.mesh = mesh.read_bytes()
    if verify and _sha(src.mesh) != rec.mesh_sha256:
        raise DatasetError(f"{src.where}: mesh {rec.mesh_file} does not match its catalog checksum")
    if rec.status == "done":
        if not rec.grasp_file:
            raise DatasetError(f"{src.where}: done but no grasp file recorded")
        gp = src.path(rec.grasp_file)
        if not gp.is_file():
            raise DatasetError(f"{src.where}: grasp file {rec.grasp_file} is missing")
        src.grasp = gp.read_bytes()
        if verify and rec.grasp_sha256 and _sha(src.grasp) != rec.grasp_sha256:
            raise DatasetError(f"{src.where}: grasp file {rec.grasp_file} does not match its catalog checksum")
    return src


def _sha(data: bytes) -> str:
    import hashlib

    return hashlib.sha256(data).hexdigest()


def _validate(src: _Source) -> _Source:
    """Grasp file validity and provenance of a merge input's object (its grasps kept on ``src``)."""
    rec = src.rec
    if rec.status != "done":
        return src
    g = read_grasp_file(src.path(rec.grasp_file), image=src.grasp)
    run = g.run
    for key, col in (("protocol", rec.protocol), ("code_version", rec.code_version)):
        if col is not None and str(run.get(key)) != str(col):
            raise DatasetError(
                f"{src.where}: grasp file says {key} {run.get(key)!r} but the catalog says {col!r} (provenance mismatch)"
            )
    if g.mesh_path() != src.path(rec.mesh_file):
        raise DatasetError(f"{src.where}: grasp file names mesh {g.obj.file!r}, not the catalog's {rec.mesh_file}")
    src.grasps = g
    src.settings = protocol_settings_key(run)  # every producer's files: the run record (old keys read as aliases)
    return src


def _write_object(dst: Path, src: _Source, place: dict[str, str | None], *, grasps: GraspSet | None = None,
                  run_extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write one object's files into the new dataset ``dst``; return its catalog columns.

    ``grasps`` (a modified set) or ``run_extra`` write a new grasp file; so does a grasp file whose
    mesh path would no longer hold; otherwise the bytes are copied as they are.
    """
    rec = src.rec
    dst_mesh = dst / place["mesh"]
    write_bytes_atomic(_parent(dst_mesh), src.mesh, fsync=False)  # the staged output is synced once, complete
    values: dict[str, Any] = dict(mesh_file=place["mesh"])
    if place["grasp"] is not None:
        dst_grasp = dst / place["grasp"]
        g = grasps if grasps is not None else src.grasps
        obj_file = g.obj.file if g is not None else read_object_file(src.path(rec.grasp_file), image=src.grasp)
        if grasps is not None or run_extra or relative_mesh_file(dst_mesh, dst_grasp) != obj_file:
            if g is None:
                g = read_grasp_file(src.path(rec.grasp_file), image=src.grasp)
            if run_extra:
                g.run.update(run_extra)
            write_grasp_file(_parent(dst_grasp), g, mesh_path=dst_mesh, fsync=False)
            sha, summary = file_sha256(dst_grasp), summary_json(g)
        else:
            write_bytes_atomic(_parent(dst_grasp), src.grasp, fsync=False)
            sha = rec.grasp_sha256
            summary = rec.summary_json or (summary_json(g) if g is not None else None)
        values.update(grasp_file=place["grasp"], grasp_sha256=sha, summary_json=summary, **_counts(src, g))
        if grasps is not None:
            for key, col in (("evaluations_total", "evaluations"), ("evaluations_valid_first", "evaluations_valid_first"),
                             ("elapsed_s", "elapsed_s")):
                if grasps.run.get(key) is not None:
                    values[col] = grasps.run[key]
    elif rec.status != "done":
        values.update(grasp_file=None, grasp_sha256=None)
    if place["views"] is not None:
        views = src.path(rec.views_file).read_bytes()
        write_bytes_atomic(_parent(dst / place["views"]), views, fsync=False)
        values.update(views_file=place["views"])
    else:
        values.update(views_file=None, views=None, views_sha256=None)
    if rec.status == "running":  # a copy is not being worked on
        values.update(status="pending", worker=None)
    return values


def _parent(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _counts(src: _Source, g: GraspSet | None) -> dict[str, int]:
    """grasps, successes, robust of the file written: from the set, else the catalog, else the file."""
    if g is None:
        r = src.rec
        if r.grasps is not None and r.successes is not None and r.robust is not None:
            return {"grasps": r.grasps, "successes": r.successes, "robust": r.robust}
        g = read_grasp_file(src.path(r.grasp_file), image=src.grasp)
    c = g.counts()
    return {"grasps": c["grasps"], "successes": c["successes"], "robust": c["robust"]}


# --------------------------------------------------------------------------------------------
# subset
# --------------------------------------------------------------------------------------------
def _subset_one(task: tuple) -> dict[str, Any]:
    """Worker: check, filter and copy one object of a subset; ``{"values"}`` or ``{"skip": why}``."""
    root, dst, rec, place, verify, min_quality = task
    src = _read_source(root, rec, verify=verify)
    grasps = None
    if min_quality is not None and rec.status == "done":
        g = read_grasp_file(src.path(rec.grasp_file), image=src.grasp)
        keep = np.nan_to_num(g.labels["quality"], nan=-1.0) >= min_quality
        if not keep.any():
            return {"skip": "no grasp with quality >= --min-quality"}
        grasps = g.select(keep)
        grasps.run["subset_min_quality"] = float(min_quality)
    return {"values": _write_object(Path(dst), src, place, grasps=grasps)}


def _check_filters(min_quality: float | None, min_size: float | None, max_size: float | None) -> None:
    if min_quality is not None and not (0.0 <= min_quality <= 1.0):
        raise DatasetError(f"--min-quality must lie in [0, 1], got {min_quality}")
    if min_size is not None and max_size is not None and min_size > max_size:
        raise DatasetError(f"--min-size {min_size} is above --max-size {max_size}")


def _check_sources(src: Catalog, sources: Sequence[str] | None) -> None:
    if not sources:
        return
    known = sorted({str(x) for x in src.distinct("source") if x})
    bad = [x for x in sources if x not in known]
    if bad:
        raise DatasetError(f"--source {bad[0]}: no object of {src.root} comes from that source "
                           f"(sources there: {', '.join(known) or 'none'})")


def subset_dataset(
    dataset: str | os.PathLike,
    out: str | os.PathLike,
    *,
    sources: Sequence[str] | None = None,
    min_size: float | None = None,
    max_size: float | None = None,
    min_quality: float | None = None,
    kind: str | None = None,
    statuses: Sequence[str] | None = ("done",),
    names: Sequence[str] | None = None,
    verify: bool = True,
    grippers: Sequence[str] | None = None,
    workers: int | None = None,
    progress: ProgressFn | None = None,
) -> Report:
    """Write the objects of ``dataset`` matching every filter to a new dataset folder ``out``.

    ``min_size``/``max_size`` bound the object's bounding-box diagonal (m, after scale);
    ``kind`` is ``core`` or ``augmented``; ``statuses`` selects catalog statuses (None = all);
    ``grippers`` keeps objects searched with those grippers (names, or spec paths as configured).
    ``min_quality`` keeps only the grasps whose DR quality is at least that value (unmeasured
    quality does not pass) and leaves out objects with none left. Meshes and grasp files are copied
    (byte for byte unless filtered; a file not filtered is not parsed); with ``verify``, checksums
    are checked first. ``workers``: processes for the checks and copies (default one per CPU).
    """
    _check_filters(min_quality, min_size, max_size)
    src_root = Path(dataset)
    if Path(out).resolve() == src_root.resolve():
        raise DatasetError("the subset must go to a new folder, not the source dataset")
    check_new_folder(out)
    rep = Report(out=Path(out))
    with open_catalog(src_root) as src:
        _check_sources(src, sources)
        filters = dict(status=statuses, source=sources, kind=kind, names=names, gripper=grippers)
        total = src.count(**filters)
        with staged_dataset(out, rep.notes) as dst:
            kept: list[tuple[ObjectRecord, float | None]] = []
            by_size: list[int] = [0]  # objects left out by size so far

            def tasks() -> Iterator[tuple]:
                placer = _Placer()
                for rec in src.iter_objects(**filters):
                    size = rec.size
                    if (min_size is not None or max_size is not None) and size is None:
                        size = mesh_size(src.absolute(rec.mesh_file), rec.scale or 1.0)
                    if min_size is not None and size < min_size:
                        rep.skipped.append((rec.name, "smaller than --min-size"))
                        by_size[0] += 1
                        continue
                    if max_size is not None and size > max_size:
                        rep.skipped.append((rec.name, "larger than --max-size"))
                        by_size[0] += 1
                        continue
                    kept.append((rec, size))
                    yield (str(src.root), str(dst.root), rec, placer.plan(src.root, rec), verify, min_quality)

            n = resolve_workers(workers, total)
            for i, res in enumerate(ordered_map(_subset_one, tasks(), n)):
                rec, size = kept[i]
                if "skip" in res:
                    rep.skipped.append((rec.name, res["skip"]))
                else:
                    new = dst.catalog.insert_record(rec, **res["values"], size=size)
                    rep.objects += 1
                    rep.grasps += new.grasps or 0
                if progress:
                    progress(i + 1 + by_size[0], total, rep.grasps)
            filters_doc = dict(sources=list(sources) if sources else None, min_size=min_size, max_size=max_size,
                               min_quality=min_quality, kind=kind, statuses=list(statuses) if statuses else None)
            dst.catalog.set_meta("subset_of", json.dumps({"dataset": str(src_root.resolve()), "filters": filters_doc,
                                                          "at": now_iso()}))
            _copy_lineage_meta(src, dst.catalog)
    return rep


def _copy_lineage_meta(src: Catalog, dst: Catalog) -> None:
    for key in ("merged_from", "generated_by", "config"):
        v = src.get_meta(key)
        if v is not None and dst.get_meta(key) is None:
            dst.set_meta(key, v)


# --------------------------------------------------------------------------------------------
# merge
# --------------------------------------------------------------------------------------------
ON_DUPLICATE = ("error", "first", "concat")


def _protocol_key(e: _Source) -> tuple[str | None, str | None]:
    return (e.rec.protocol, e.settings)


def _describe_protocols(protocols: dict[tuple, list[str]]) -> str:
    names = {k[0] for k in protocols}
    if len(names) == 1:  # one name, different settings (an edited or differently versioned protocol)
        return "; ".join(f"{k[0]!r} with settings #{i + 1}: e.g. {v[0]}" for i, (k, v) in enumerate(protocols.items()))
    return "; ".join(f"{k[0]!r}: e.g. {v[0]}" for k, v in protocols.items())


def _check_lineage(name: str, entries: list[_Source]) -> None:
    """The same object in several inputs must be the same mesh with the same lineage and protocol."""
    first = entries[0]
    for e in entries[1:]:
        where = f"object {name!r} ({first.root} and {e.root})"
        if e.rec.mesh_sha256 != first.rec.mesh_sha256:
            raise DatasetError(f"conflict: {where} has different meshes (mesh sha256 differs)")
        if e.rec.core_object != first.rec.core_object:
            raise DatasetError(f"conflict: {where} has different core objects "
                               f"({first.rec.core_object!r} vs {e.rec.core_object!r})")
        if e.rec.augmentation_json != first.rec.augmentation_json and e.rec.augmentation is not None \
                and first.rec.augmentation is not None \
                and not np.allclose(e.rec.augmentation, first.rec.augmentation):
            raise DatasetError(f"conflict: {where} has different augmentation matrices")
    done = [e for e in entries if e.rec.status == "done"]
    for e in done[1:]:
        if _protocol_key(e) != _protocol_key(done[0]):
            same = e.rec.protocol == done[0].rec.protocol
            raise DatasetError(
                f"conflict: object {name!r} was labelled under protocol {done[0].rec.protocol!r} in "
                f"{done[0].root} and {e.rec.protocol!r}{' with other settings' if same else ''} in {e.root}"
            )


def _choose(name: str, entries: list[_Source], on_duplicate: str,
            notes: list[str]) -> tuple[_Source, GraspSet | None, dict[str, Any]]:
    """Which input's row (and, for ``concat``, which stacked grasps) the merged dataset keeps."""
    done = [e for e in entries if e.rec.status == "done"]
    if not done:
        return entries[0], None, {}
    distinct = {e.rec.grasp_sha256: e for e in done}
    if len(distinct) == 1:
        return done[0], None, {}
    if on_duplicate == "error":
        raise DatasetError(
            f"conflict: object {name!r} has different grasp files in {done[0].root} and "
            f"{done[1].root}; pass --on-duplicate first (keep the first) or concat (stack them)"
        )
    if on_duplicate == "first":
        notes.append(f"{name}: kept the grasps of {done[0].root}")
        return done[0], None, {}
    uniq = list(distinct.values())
    g = GraspSet.concatenate([e.grasps for e in uniq])
    g.run["merged_from"] = json.dumps([str(e.root.resolve()) for e in uniq])
    if len({e.rec.code_version for e in uniq}) > 1:
        g.run["code_version"] = ",".join(sorted({str(e.rec.code_version) for e in uniq}))
    notes.append(f"{name}: stacked the grasps of {len(uniq)} datasets")
    return done[0], g, {"code_version": g.run["code_version"],
                        "seed": None if len({e.rec.seed for e in uniq}) > 1 else done[0].rec.seed}


def _merge_one(task: tuple) -> dict[str, Any]:
    """Worker: read, check and copy one object of a merge (every input's copy of it)."""
    name, entries, dst, place, on_duplicate = task
    sources = [_validate(_read_source(root, rec)) for root, rec in entries]
    _check_lineage(name, sources)
    notes: list[str] = []
    chosen, g, changes = _choose(name, sources, on_duplicate, notes)
    values = _write_object(Path(dst), chosen, place, grasps=g)
    values.update(changes)
    keys = [(_protocol_key(e), f"{e.rec.name} ({e.root})") for e in sources if e.rec.status == "done"]
    return {"values": values, "notes": notes, "protocols": keys}


def _merge_sources(cats: list[Catalog]) -> list[dict[str, Any]]:
    """The ``merged_from`` meta entry: each input dataset and what it held."""
    sources = []
    for cat in cats:
        prior = cat.get_meta("merged_from")
        sources.append({
            "dataset": str(cat.root.resolve()),
            "created_at": cat.get_meta("created_at"),
            "objects": len(cat),
            "code_versions": cat.distinct("code_version"),
            "protocols": cat.distinct("protocol"),
            "merged_from": json.loads(prior) if prior else None,
        })
    return sources


def _check_inputs(inputs: Sequence[str | os.PathLike], out: str | os.PathLike, on_duplicate: str) -> list[Path]:
    if on_duplicate not in ON_DUPLICATE:
        raise DatasetError(f"on_duplicate must be one of {', '.join(ON_DUPLICATE)}, not {on_duplicate!r}")
    if len(inputs) < 1:
        raise DatasetError("merge needs at least one dataset")
    out_r = Path(out).resolve()
    roots = [Path(p) for p in inputs]
    for r in roots:
        if r.resolve() == out_r:
            raise DatasetError(f"{r}: the merge output must be a new folder, not one of its inputs")
    if len({r.resolve() for r in roots}) != len(roots):
        raise DatasetError("the same dataset is given twice")
    check_new_folder(out)
    return roots


def merge_datasets(
    inputs: Sequence[str | os.PathLike],
    out: str | os.PathLike,
    *,
    on_duplicate: str = "error",
    allow_mixed_protocols: bool = False,
    workers: int | None = None,
    progress: ProgressFn | None = None,
) -> Report:
    """Merge datasets (made by different people) into a new dataset folder ``out``.

    Every input object is checked (mesh and grasp file checksums, grasp file validity, provenance:
    the grasp file's protocol and code version must match the catalog), one object at a time;
    the output appears only when all passed. Refused, naming the object: the same object name with
    different mesh checksums, different lineage, or different protocols. The same object done in
    several inputs with different grasp files is refused too unless ``on_duplicate`` is ``first``
    (keep the first input's) or ``concat`` (stack the grasps; evaluation counts add up); identical
    files are kept once. Datasets labelled under different protocols are refused unless
    ``allow_mixed_protocols``. ``workers``: processes for the per-object work (default one per CPU).
    """
    roots = _check_inputs(inputs, out, on_duplicate)
    cats: list[Catalog] = []
    rep = Report(out=Path(out))
    try:
        for r in roots:
            cats.append(open_catalog(r))
        by_name: dict[str, list[tuple[str, ObjectRecord]]] = {}
        for cat in cats:
            for rec in cat.iter_objects():
                by_name.setdefault(rec.name, []).append((str(cat.root), rec))
        with staged_dataset(out, rep.notes) as dst:
            _merge_stream(by_name, dst, on_duplicate, allow_mixed_protocols, rep, workers, progress)
            dst.catalog.set_meta("merged_from", json.dumps(_merge_sources(cats)))
            dst.catalog.set_meta("merged_at", now_iso())
        return rep
    finally:
        for c in cats:
            c.close()


def _merge_stream(by_name: dict[str, list[tuple[str, ObjectRecord]]], dst: Dataset, on_duplicate: str,
                  allow_mixed: bool, rep: Report, workers: int | None, progress: ProgressFn | None) -> None:
    """Stream every object of a merge through the workers; insert the rows in order."""
    placer = _Placer()
    names = list(by_name)

    def tasks() -> Iterator[tuple]:
        for name in names:
            entries = by_name[name]
            done = [rec for _, rec in entries if rec.status == "done"]
            chosen = done[0] if done else entries[0][1]
            root = next(r for r, rec in entries if rec is chosen)
            yield (name, entries, str(dst.root), placer.plan(Path(root), chosen), on_duplicate)

    protocols: dict[tuple, list[str]] = {}
    for i, res in enumerate(ordered_map(_merge_one, tasks(), resolve_workers(workers, len(names)))):
        for key, example in res["protocols"]:
            protocols.setdefault(tuple(key), []).append(example)
        if len(protocols) > 1 and not allow_mixed:
            raise DatasetError(f"the datasets were labelled under different protocols ({_describe_protocols(protocols)}); "
                               "pass --allow-mixed-protocols to merge them anyway")
        entries = by_name[names[i]]
        done = [rec for _, rec in entries if rec.status == "done"]
        new = dst.catalog.insert_record(done[0] if done else entries[0][1], **res["values"])
        rep.notes.extend(res["notes"])
        rep.objects += 1
        rep.grasps += new.grasps or 0
        if progress:
            progress(i + 1, len(names), rep.grasps)
