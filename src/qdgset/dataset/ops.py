"""Dataset-to-dataset operations: subset and merge (each writes a new, self-contained dataset folder)."""

from __future__ import annotations

import json
import os
import secrets
import shutil
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.atomic import copy_atomic
from qdgset.dataset.catalog import CATALOG_NAME, Catalog, ObjectRecord, now_iso, open_catalog
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.runrecord import protocol_settings_key
from qdgset.dataset.views import VIEWS_DIR
from qdgset.dataset.folder import GRASPS_DIR, MESHES_DIR, Dataset, mesh_size
from qdgset.dataset.graspfile import (
    GraspSet,
    file_sha256,
    read_grasp_file,
    relative_mesh_file,
    write_grasp_file,
)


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


def check_new_folder(out: str | os.PathLike) -> Path:
    """An output folder must be absent or empty."""
    out = Path(out)
    if out.exists():
        if not out.is_dir():
            raise DatasetError(f"{out}: exists and is not a folder")
        if any(out.iterdir()):
            raise DatasetError(f"{out}: output folder is not empty (choose a new one)")
    return out


@contextmanager
def staged_dataset(out: str | os.PathLike) -> Iterator[Dataset]:
    """A new dataset built in a hidden sibling folder and renamed to ``out`` only when complete.

    An operation that fails (or is killed) leaves no partial dataset under ``out``.
    """
    out = check_new_folder(out).absolute()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.partial-{os.getpid()}-{secrets.token_hex(3)}")
    ds = Dataset.create(tmp)
    try:
        yield ds
        ds.close()
        check_new_folder(out)
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
        ds.root = out
    except BaseException:
        ds.close()
        shutil.rmtree(tmp, ignore_errors=True)
        raise


class _Writer:
    """Copies objects (mesh, grasp file, views file, catalog row) into a new dataset, keeping relative paths."""

    def __init__(self, dst: Dataset) -> None:
        self.dst = dst
        self.used: set[str] = set()

    def _place(self, preferred: str | None, canonical: str) -> str:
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

    def add(
        self,
        src: Catalog,
        rec: ObjectRecord,
        *,
        grasps: GraspSet | None = None,
        rewrite: bool = False,
        run_extra: dict[str, Any] | None = None,
        changes: dict[str, Any] | None = None,
    ) -> ObjectRecord:
        """Copy one object; ``grasps`` (a modified set) or ``rewrite`` write a new grasp file."""
        root = self.dst.root
        src_mesh = src.absolute(rec.mesh_file)
        suffix = Path(rec.mesh_file).suffix
        mesh_rel = self._place(rec.mesh_file, f"{MESHES_DIR}/{rec.name}{suffix}")
        dst_mesh = root / mesh_rel
        copy_atomic(src_mesh, dst_mesh)
        values: dict[str, Any] = dict(mesh_file=mesh_rel)
        if rec.status == "done" and rec.grasp_file:
            src_grasp = src.absolute(rec.grasp_file)
            g = grasps if grasps is not None else read_grasp_file(src_grasp)
            grasp_rel = self._place(rec.grasp_file, f"{GRASPS_DIR}/{rec.name}.h5")
            dst_grasp = root / grasp_rel
            if run_extra:
                g.run.update(run_extra)
            if grasps is not None or rewrite or run_extra or relative_mesh_file(dst_mesh, dst_grasp) != g.obj.file:
                write_grasp_file(dst_grasp, g, mesh_path=dst_mesh)
                sha = file_sha256(dst_grasp)
            else:
                copy_atomic(src_grasp, dst_grasp)
                sha = rec.grasp_sha256
            c = g.counts()
            values.update(grasp_file=grasp_rel, grasp_sha256=sha, grasps=c["grasps"], successes=c["successes"],
                          robust=c["robust"])
            if grasps is not None:
                for key, col in (("evaluations_total", "evaluations"), ("evaluations_valid_first", "evaluations_valid_first"),
                                 ("elapsed_s", "elapsed_s")):
                    if g.run.get(key) is not None:
                        values[col] = g.run[key]
        elif rec.status != "done":
            values.update(grasp_file=None, grasp_sha256=None)
        if rec.views_file and src.absolute(rec.views_file).is_file():  # camera views travel with the object
            views_rel = self._place(rec.views_file, f"{VIEWS_DIR}/{rec.name}.h5")
            copy_atomic(src.absolute(rec.views_file), root / views_rel)
            values.update(views_file=views_rel)
        else:
            values.update(views_file=None, views=None, views_sha256=None)
        if rec.status == "running":  # a copy is not being worked on
            values.update(status="pending", worker=None)
        values.update(changes or {})
        return self.dst.catalog.insert_record(rec, **values)


# --------------------------------------------------------------------------------------------
# subset
# --------------------------------------------------------------------------------------------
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
) -> Report:
    """Write the objects of ``dataset`` matching every filter to a new dataset folder ``out``.

    ``min_size``/``max_size`` bound the object's bounding-box diagonal (m, after scale);
    ``kind`` is ``core`` or ``augmented``; ``statuses`` selects catalog statuses (None = all);
    ``grippers`` keeps objects searched with those grippers (names, or spec paths as configured).
    ``min_quality`` keeps only the grasps whose DR quality is at least that value (unmeasured
    quality does not pass) and leaves out objects with none left. Meshes and grasp files are copied
    (byte for byte unless filtered); with ``verify``, checksums are checked first.
    """
    if min_quality is not None and not (0.0 <= min_quality <= 1.0):
        raise DatasetError(f"--min-quality must lie in [0, 1], got {min_quality}")
    if min_size is not None and max_size is not None and min_size > max_size:
        raise DatasetError(f"--min-size {min_size} is above --max-size {max_size}")
    src_root = Path(dataset)
    if Path(out).resolve() == src_root.resolve():
        raise DatasetError("the subset must go to a new folder, not the source dataset")
    check_new_folder(out)
    with open_catalog(src_root) as src:
        if sources:
            known = sorted({str(x) for x in src.distinct("source") if x})
            bad = [x for x in sources if x not in known]
            if bad:
                raise DatasetError(
                    f"--source {bad[0]}: no object of {src_root} comes from that source "
                    f"(sources there: {', '.join(known) or 'none'})"
                )
        records = src.objects(status=statuses, source=sources, kind=kind, names=names, gripper=grippers)
        with staged_dataset(out) as dst:
            rep = Report(out=Path(out))
            writer = _Writer(dst)
            for rec in records:
                size = rec.size
                if (min_size is not None or max_size is not None) and size is None:
                    size = mesh_size(src.absolute(rec.mesh_file), rec.scale or 1.0)
                if min_size is not None and size < min_size:
                    rep.skipped.append((rec.name, "smaller than --min-size"))
                    continue
                if max_size is not None and size > max_size:
                    rep.skipped.append((rec.name, "larger than --max-size"))
                    continue
                if verify:
                    _verify_files(src, rec)
                grasps = None
                if min_quality is not None and rec.status == "done":
                    g = read_grasp_file(src.absolute(rec.grasp_file))
                    q = g.labels["quality"]
                    keep = np.nan_to_num(q, nan=-1.0) >= min_quality
                    if not keep.any():
                        rep.skipped.append((rec.name, "no grasp with quality >= --min-quality"))
                        continue
                    grasps = g.select(keep)
                    grasps.run["subset_min_quality"] = float(min_quality)
                new = writer.add(src, rec, grasps=grasps, changes={"size": size})
                rep.objects += 1
                rep.grasps += new.grasps or 0
            filters = dict(sources=list(sources) if sources else None, min_size=min_size, max_size=max_size,
                           min_quality=min_quality, kind=kind, statuses=list(statuses) if statuses else None)
            dst.catalog.set_meta("subset_of", json.dumps({"dataset": str(src_root.resolve()), "filters": filters,
                                                          "at": now_iso()}))
            _copy_lineage_meta(src, dst.catalog)
    return rep


def _copy_lineage_meta(src: Catalog, dst: Catalog) -> None:
    for key in ("merged_from", "generated_by", "config"):
        v = src.get_meta(key)
        if v is not None and dst.get_meta(key) is None:
            dst.set_meta(key, v)


def _verify_files(cat: Catalog, rec: ObjectRecord) -> None:
    mesh = cat.absolute(rec.mesh_file)
    if not mesh.is_file():
        raise DatasetError(f"object {rec.name!r} in {cat.root}: mesh {rec.mesh_file} is missing")
    if file_sha256(mesh) != rec.mesh_sha256:
        raise DatasetError(f"object {rec.name!r} in {cat.root}: mesh {rec.mesh_file} does not match its catalog checksum")
    if rec.status == "done":
        if not rec.grasp_file:
            raise DatasetError(f"object {rec.name!r} in {cat.root}: done but no grasp file recorded")
        gp = cat.absolute(rec.grasp_file)
        if not gp.is_file():
            raise DatasetError(f"object {rec.name!r} in {cat.root}: grasp file {rec.grasp_file} is missing")
        if rec.grasp_sha256 and file_sha256(gp) != rec.grasp_sha256:
            raise DatasetError(
                f"object {rec.name!r} in {cat.root}: grasp file {rec.grasp_file} does not match its catalog checksum"
            )


# --------------------------------------------------------------------------------------------
# merge
# --------------------------------------------------------------------------------------------
ON_DUPLICATE = ("error", "first", "concat")


@dataclass
class _Entry:
    cat: Catalog
    rec: ObjectRecord
    grasps: GraspSet | None
    protocol_settings: str | None  # canonical JSON of the protocol's settings (run record)


def _validate(cat: Catalog, rec: ObjectRecord) -> _Entry:
    """Checksums, grasp file validity and provenance of one object of a merge input."""
    _verify_files(cat, rec)
    where = f"object {rec.name!r} in {cat.root}"
    g = None
    settings = None
    if rec.status == "done":
        g = read_grasp_file(cat.absolute(rec.grasp_file))
        run = g.run
        for key, col in (("protocol", rec.protocol), ("code_version", rec.code_version)):
            if col is not None and str(run.get(key)) != str(col):
                raise DatasetError(
                    f"{where}: grasp file says {key} {run.get(key)!r} but the catalog says {col!r} (provenance mismatch)"
                )
        if g.mesh_path() != cat.absolute(rec.mesh_file):
            raise DatasetError(f"{where}: grasp file names mesh {g.obj.file!r}, not the catalog's {rec.mesh_file}")
        settings = protocol_settings_key(run)  # every producer's files: the run record (old keys read as aliases)
    return _Entry(cat, rec, g, settings)


def _protocol_key(e: _Entry) -> tuple[str | None, str | None]:
    return (e.rec.protocol, e.protocol_settings)


def _describe_protocols(protocols: dict[tuple, list[str]]) -> str:
    names = {k[0] for k in protocols}
    if len(names) == 1:  # one name, different settings (an edited or differently versioned protocol)
        return "; ".join(f"{k[0]!r} with settings #{i + 1}: e.g. {v[0]}" for i, (k, v) in enumerate(protocols.items()))
    return "; ".join(f"{k[0]!r}: e.g. {v[0]}" for k, v in protocols.items())


def _check_lineage(name: str, entries: list[_Entry]) -> None:
    """The same object in several inputs must be the same mesh with the same lineage and protocol."""
    first = entries[0]
    for e in entries[1:]:
        where = f"object {name!r} ({first.cat.root} and {e.cat.root})"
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
                f"{done[0].cat.root} and {e.rec.protocol!r}{' with other settings' if same else ''} in {e.cat.root}"
            )


def _choose(name: str, entries: list[_Entry], on_duplicate: str,
            notes: list[str]) -> tuple[_Entry, GraspSet | None, dict[str, Any]]:
    """Which input's row (and, for ``concat``, which stacked grasps) the merged dataset keeps."""
    done = [e for e in entries if e.rec.status == "done"]
    if not done:
        return entries[0], None, {}
    distinct = {e.rec.grasp_sha256: e for e in done}
    if len(distinct) == 1:
        return done[0], None, {}
    if on_duplicate == "error":
        raise DatasetError(
            f"conflict: object {name!r} has different grasp files in {done[0].cat.root} and "
            f"{done[1].cat.root}; pass --on-duplicate first (keep the first) or concat (stack them)"
        )
    if on_duplicate == "first":
        notes.append(f"{name}: kept the grasps of {done[0].cat.root}")
        return done[0], None, {}
    uniq = list(distinct.values())
    g = GraspSet.concatenate([e.grasps for e in uniq])
    g.run["merged_from"] = json.dumps([str(e.cat.root.resolve()) for e in uniq])
    if len({e.rec.code_version for e in uniq}) > 1:
        g.run["code_version"] = ",".join(sorted({str(e.rec.code_version) for e in uniq}))
    notes.append(f"{name}: stacked the grasps of {len(uniq)} datasets")
    return done[0], g, {"code_version": g.run["code_version"],
                        "seed": None if len({e.rec.seed for e in uniq}) > 1 else done[0].rec.seed}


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


def merge_datasets(
    inputs: Sequence[str | os.PathLike],
    out: str | os.PathLike,
    *,
    on_duplicate: str = "error",
    allow_mixed_protocols: bool = False,
) -> Report:
    """Merge datasets (made by different people) into a new dataset folder ``out``.

    Every input object is checked first (mesh and grasp file checksums, grasp file validity,
    provenance: the grasp file's protocol and code version must match the catalog); nothing is
    written unless all pass. Refused, naming the object: the same object name with different mesh
    checksums, different lineage, or different protocols. The same object done in several inputs
    with different grasp files is refused too unless ``on_duplicate`` is ``first`` (keep the first
    input's) or ``concat`` (stack the grasps; evaluation counts add up); identical files are kept
    once. Datasets labelled under different protocols are refused unless ``allow_mixed_protocols``.
    """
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
    cats: list[Catalog] = []
    try:
        for r in roots:
            cats.append(open_catalog(r))
        by_name: dict[str, list[_Entry]] = {}
        protocols: dict[tuple, list[str]] = {}
        for cat in cats:
            for rec in cat.objects():
                e = _validate(cat, rec)
                by_name.setdefault(rec.name, []).append(e)
                if rec.status == "done":
                    protocols.setdefault(_protocol_key(e), []).append(f"{rec.name} ({cat.root})")
        notes: list[str] = []
        chosen = []
        for name, entries in by_name.items():
            _check_lineage(name, entries)
            chosen.append(_choose(name, entries, on_duplicate, notes))
        if len(protocols) > 1 and not allow_mixed_protocols:
            raise DatasetError(f"the datasets were labelled under different protocols ({_describe_protocols(protocols)}); "
                               "pass --allow-mixed-protocols to merge them anyway")
        with staged_dataset(out) as dst:
            rep = Report(out=Path(out), notes=notes)
            writer = _Writer(dst)
            for e, g, changes in chosen:
                new = writer.add(e.cat, e.rec, grasps=g, changes=changes)
                rep.objects += 1
                rep.grasps += new.grasps or 0
            dst.catalog.set_meta("merged_from", json.dumps(_merge_sources(cats)))
            dst.catalog.set_meta("merged_at", now_iso())
        return rep
    finally:
        for c in cats:
            c.close()
