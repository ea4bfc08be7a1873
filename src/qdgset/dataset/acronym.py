"""Read ACRONYM grasp files and import them into a qdgset dataset, optionally re-labelled by our physics.

ACRONYM files (``grasps/transforms``, ``grasps/qualities/flex/object_in_gripper``, ``object/file``
relative to a mesh root folder, ``object/scale``, ``object/mass``) use the same gripper frame as
qdgset (docs/conventions.md), so transforms carry over unchanged. ACRONYM meshes are stored
unscaled and scaled by ``object/scale`` on load; on import the scale is baked into the copied mesh (written as
``.obj``) so that the dataset's mesh file is the grasp frame, and ``object/scale`` becomes 1.

Labels: the originals are always kept as ``grasps/qualities/acronym/object_in_gripper``. Without
re-labelling, qdgset's labels are derived from them under the protocol ``acronym-flex`` (ACRONYM's
FleX gravity shake): valid = 1 (ACRONYM's grasps are collision-free samples), touched = success =
robust = object_in_gripper, fitness = 2·robust, quality = NaN. With a ``relabel`` callable
``relabel(mesh_path, transforms, mass) -> dict`` the labels come from our simulator; the dict holds
the label arrays (``valid, touched, success, fitness, robust, quality`` and optionally ``dr_holds,
dr_trials``) and may add fields of the run record (:class:`qdgset.dataset.runrecord.RunRecord`:
``protocol``, ``protocol_settings``, ``seed``, ``engine``, ``robust_k``, ``final_dr``,
``evaluations_total``, ``evaluations_valid_first``, ``search_counters``, ``decomposition``); other
keys are not recorded.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.atomic import atomic_path, copy_atomic
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.folder import MESHES_DIR, Dataset, mesh_size
from qdgset.dataset.graspfile import (
    LABEL_KEYS,
    OPTIONAL_LABEL_KEYS,
    GraspSet,
    ObjectInfo,
    file_sha256,
    open_h5,
    read_str,
    write_grasp_file,
)
from qdgset.dataset.ops import Report
from qdgset.dataset.parallel import ordered_map, resolve_workers
from qdgset.dataset.staging import remove_dead_temp_files
from qdgset.dataset.runrecord import RunRecord, evaluation_record
from qdgset.dataset.schema import safe_name
from qdgset.sim.protocol import DEFAULT_PROTOCOL
from qdgset.sim.results import TrialResults

#: The run-record fields a ``relabel`` callable may return (what :func:`_import_one` records).
RELABEL_RECORD_FIELDS = ("protocol", "protocol_settings", "seed", "engine", "robust_k", "final_dr", "evaluations_total",
                         "evaluations_valid_first", "search_counters", "decomposition")

#: Protocol name of labels derived from ACRONYM's own ``object_in_gripper``.
ACRONYM_PROTOCOL = "acronym-flex"
#: ``relabel(mesh_path, transforms, mass_or_None) -> {label: array, run attribute: value}``.
Relabel = Callable[[Path, np.ndarray, "float | None"], Mapping[str, Any]]


@dataclass
class AcronymGrasps:
    """The content of one ACRONYM grasp file (NaN for absent object properties)."""

    path: Path
    transforms: np.ndarray
    object_in_gripper: np.ndarray
    mesh_file: str
    scale: float
    mass: float
    com: np.ndarray
    density: float
    friction: float


def read_acronym_file(path: str | os.PathLike) -> AcronymGrasps:
    """Read an ACRONYM-style HDF5 grasp file; DatasetError naming the file and the problem."""
    import h5py

    p = Path(path)
    f = open_h5(p)
    try:
        with f:
            for key in ("grasps/transforms", "grasps/qualities/flex/object_in_gripper", "object/file"):
                if key not in f or not isinstance(f[key], h5py.Dataset):
                    raise DatasetError(f"{p}: missing {key!r} (not an ACRONYM grasp file?)")
            t = np.asarray(f["grasps/transforms"][()], dtype=np.float64)
            oig = np.asarray(f["grasps/qualities/flex/object_in_gripper"][()]).reshape(-1)
            mesh_file = read_str(f["object/file"])

            def scalar(key: str, default: float) -> float:
                if key not in f:
                    return default
                return float(np.asarray(f[key][()], dtype=np.float64).reshape(-1)[0])

            scale = scalar("object/scale", 1.0)
            mass = scalar("object/mass", math.nan)
            density = scalar("object/density", math.nan)
            friction = scalar("object/friction", math.nan)
            com = np.asarray(f["object/com"][()], dtype=np.float64).reshape(-1) if "object/com" in f else np.full(3, np.nan)
    except DatasetError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise DatasetError(f"{p}: corrupt ACRONYM file ({type(exc).__name__}: {exc})") from exc
    if t.ndim != 3 or t.shape[1:] != (4, 4):
        raise DatasetError(f"{p}: grasps/transforms has shape {t.shape}, expected (N,4,4)")
    if oig.shape != (t.shape[0],):
        raise DatasetError(f"{p}: object_in_gripper has {oig.size} values for {t.shape[0]} grasps")
    if not (np.isfinite(scale) and scale > 0):
        raise DatasetError(f"{p}: object/scale must be positive, got {scale}")
    if com.shape != (3,):
        com = np.full(3, np.nan)
    if not (np.isfinite(mass) and mass > 0):
        mass = math.nan
    return AcronymGrasps(p, t, oig, mesh_file, scale, mass, com, density, friction)


def resolve_acronym_mesh(a: AcronymGrasps, mesh_root: str | os.PathLike | None = None) -> Path:
    """Find the mesh an ACRONYM file names: under ``mesh_root``, else beside the file or its parent."""
    rel = Path(a.mesh_file)
    if rel.is_absolute():
        cands = [rel]
    elif mesh_root is not None:
        cands = [Path(mesh_root) / rel]
    else:
        cands = [a.path.parent / rel, a.path.parent.parent / rel]
    for c in cands:
        if c.is_file():
            return c.resolve()
    hint = "" if mesh_root is not None else " (pass --mesh-root, the folder that holds ACRONYM's 'meshes/')"
    raise DatasetError(f"{a.path}: mesh {a.mesh_file!r} not found at {', '.join(str(c) for c in cands)}{hint}")


def labels_from_acronym(object_in_gripper: np.ndarray) -> dict[str, np.ndarray]:
    """qdgset labels derived from ACRONYM's success label (protocol ``acronym-flex``; see module doc)."""
    s = (np.asarray(object_in_gripper) > 0.5).astype(np.int8)
    return {
        "valid": np.ones_like(s),
        "touched": s.copy(),
        "success": s.copy(),
        "fitness": (2 * s).astype(np.int8),
        "robust": s.copy(),
        "quality": np.full(s.shape, np.nan),
    }


def _check_rigid(p: Path, t: np.ndarray) -> None:
    if not np.isfinite(t).all():
        raise DatasetError(f"{p}: grasps/transforms contains non-finite values")
    if len(t) == 0:
        return
    r = t[:, :3, :3]
    err = np.abs(np.einsum("nji,njk->nik", r, r) - np.eye(3)).max()
    if err > 1e-4 or np.abs(t[:, 3] - [0, 0, 0, 1]).max() > 1e-6:
        raise DatasetError(f"{p}: grasps/transforms are not rigid transforms")


@dataclass
class _ImportTask:
    """One ACRONYM file to import as object ``name`` of the dataset at ``root`` (plain data: it
    travels to a worker process). ``existing``: the catalog row of an object already registered."""

    root: str
    file: Path
    name: str
    mesh_root: str | None
    protocol: str | None
    source: str
    existing: dict[str, Any] | None = None


def _place_mesh(task: _ImportTask, a: AcronymGrasps) -> tuple[str, str, float, dict[str, Any]]:
    """Write the object's mesh into ``meshes/`` (the scale baked in, as ``.obj``, where it is not 1);
    return (mesh file relative to the dataset, its sha256, its size in m, the catalog's extra)."""
    import trimesh

    root = Path(task.root)
    src_mesh = resolve_acronym_mesh(a, task.mesh_root)
    extra = {"acronym_file": str(task.file.resolve()), "acronym_mesh": a.mesh_file, "acronym_scale": a.scale}
    ex = task.existing
    if a.scale != 1.0:
        if ex is not None:  # a registered object keeps its mesh
            return ex["mesh_file"], ex["mesh_sha256"], ex["size"], extra
        try:
            m = trimesh.load(str(src_mesh), force="mesh", process=False)
        except Exception as exc:  # trimesh raises many kinds
            raise DatasetError(f"{src_mesh}: not a readable mesh ({exc})") from exc
        m.apply_scale(a.scale)
        dst = root / MESHES_DIR / f"{task.name}.obj"
        dst.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(dst) as tmp:
            m.export(str(tmp), file_type="obj")
        sha = file_sha256(dst)
    else:
        dst = root / MESHES_DIR / f"{task.name}{src_mesh.suffix.lower()}"
        sha = file_sha256(src_mesh)
        if ex is not None:
            if ex["mesh_sha256"] != sha:
                raise DatasetError(f"object {task.name!r} is already in {root} with a different mesh")
            return ex["mesh_file"], sha, ex["size"], extra
        if not (dst.exists() and file_sha256(dst) == sha):
            copy_atomic(src_mesh, dst)
    return f"{MESHES_DIR}/{dst.name}", sha, mesh_size(dst, 1.0), extra


def _labelled(task: _ImportTask, a: AcronymGrasps, mesh: Path, relabel: Relabel | None) -> GraspSet:
    """The object's grasp set: ACRONYM's labels carried over, or re-labelled by ``relabel``."""
    t0 = time.perf_counter()
    f, source = task.file, task.source
    extra_run = {"acronym_file": str(f.resolve()), "acronym_scale": a.scale}
    obj_updates: dict[str, Any] = {}
    mass = None if math.isnan(a.mass) else a.mass
    if relabel is None:
        labels = labels_from_acronym(a.object_in_gripper)
        record = RunRecord(method="acronym-import", protocol=ACRONYM_PROTOCOL, protocol_settings="{}", seed=-1,
                           evaluations_total=0, evaluations_valid_first=0, elapsed_s=0.0, engine="flex",
                           source=source, extra=extra_run)
    else:
        res = dict(relabel(mesh, a.transforms.copy(), mass))
        obj_updates = {k[len("object_"):]: res.pop(k) for k in list(res) if k.startswith("object_")}
        labels = {k: res.pop(k) for k in LABEL_KEYS + OPTIONAL_LABEL_KEYS if k in res}
        missing = [k for k in LABEL_KEYS if k not in labels]
        if missing:
            raise DatasetError(f"relabel returned no {missing} for {f}")
        if (res.get("protocol") or task.protocol) is None:
            raise DatasetError("relabel needs a protocol name (pass protocol= or return 'protocol')")
        n_dr = int(np.sum(labels.get("dr_trials", 0)))
        record = RunRecord(
            method="acronym-relabel", protocol=str(res.get("protocol") or task.protocol),
            protocol_settings=str(res.get("protocol_settings") or "{}"), seed=int(res.get("seed", -1)),
            evaluations_total=int(res.get("evaluations_total", len(a.transforms) + n_dr)),
            evaluations_valid_first=int(res.get("evaluations_valid_first",
                                                np.sum(np.asarray(labels["valid"]) > 0))),
            elapsed_s=0.0, engine=str(res.get("engine", "mujoco")), robust_k=int(res.get("robust_k", 0)),
            final_dr=int(res.get("final_dr", 0)), search_counters=dict(res.get("search_counters") or {}),
            decomposition=str(res.get("decomposition", "")), source=source, extra=extra_run,
        )
    record.elapsed_s = time.perf_counter() - t0
    return GraspSet(
        transforms=a.transforms,
        labels=labels,
        obj=ObjectInfo(**{**dict(file=".", scale=1.0, mass=a.mass, com=a.com, density=a.density,
                                     friction=a.friction), **obj_updates}),
        run=record.attrs(),
        extra_qualities={"acronym/object_in_gripper": a.object_in_gripper},
    )


def _convert_one(task: _ImportTask, relabel: Relabel | None = None) -> dict[str, Any]:
    """Import one ACRONYM file's mesh and grasp file into the dataset folder (no catalog access:
    the main process records the result). Returns ``{"mesh", "grasps"}`` or ``{"error"}``."""
    out: dict[str, Any] = {}
    try:
        a = read_acronym_file(task.file)
        _check_rigid(task.file, a.transforms)
        mesh_rel, sha, size, extra = _place_mesh(task, a)
        mass = None if math.isnan(a.mass) else a.mass
        out["mesh"] = dict(mesh_file=mesh_rel, mesh_sha256=sha, size=size, mass=mass, extra=extra,
                           source_path=str(task.file.resolve()))
        mesh = (Path(task.root) / mesh_rel).resolve()
        g = _labelled(task, a, mesh, relabel)
        g.obj.name, g.obj.sha256 = task.name, sha
        path = write_grasp_file(Path(task.root) / "grasps" / f"{task.name}.h5", g, mesh_path=mesh)
        out["grasps"], out["sha256"] = g, file_sha256(path)
    except DatasetError as exc:
        out["error"] = str(exc)
    return out


def _import_tasks(ds: Dataset, files: list[Path], names: list[str], mesh_root: str | os.PathLike | None,
                  protocol: str | None, source: str, rep: Report) -> list[_ImportTask]:
    tasks = []
    for f, name in zip(files, names):
        existing = None
        if name in ds.catalog:
            rec = ds.catalog.get(name)
            if rec.status == "done":
                rep.skipped.append((name, "already imported"))
                continue
            existing = {"mesh_file": rec.mesh_file, "mesh_sha256": rec.mesh_sha256, "size": rec.size}
        tasks.append(_ImportTask(str(ds.root), f, name, None if mesh_root is None else str(mesh_root), protocol,
                                 source, existing))
    return tasks


def _record(ds: Dataset, task: _ImportTask, res: dict[str, Any], keep_going: bool, rep: Report,
            progress: Callable[[str], None] | None) -> None:
    """Record one converted file in the catalog (the only writer): registered, done or failed."""
    name = task.name
    m = res.get("mesh")
    if m is not None and name not in ds.catalog:
        ds.catalog.add_object(name, m["mesh_file"], m["mesh_sha256"], size=m["size"], source=task.source,
                              source_path=m["source_path"], mass=m["mass"], extra=m["extra"])
    if "error" in res:
        if not keep_going:
            raise DatasetError(res["error"])
        if name in ds.catalog:
            ds.catalog.mark_failed(name, res["error"])
        rep.skipped.append((name, "failed"))
        rep.notes.append(res["error"])
        return
    rec = ds.catalog.mark_done(name, ds.grasp_path(name), grasps=res["grasps"], sha256=res["sha256"])
    rep.objects += 1
    rep.grasps += rec.grasps or 0
    if progress:
        progress(f"{name}: {rec.grasps} grasps, {rec.robust} robust")


def import_acronym(
    files: Sequence[str | os.PathLike],
    out: str | os.PathLike,
    *,
    mesh_root: str | os.PathLike | None = None,
    relabel: Relabel | None = None,
    protocol: str | None = None,
    source: str = "acronym",
    keep_going: bool = False,
    progress: Callable[[str], None] | None = None,
    workers: int | None = None,
    on_progress: Callable[[int, int, int], None] | None = None,
) -> Report:
    """Import ACRONYM grasp files into the dataset ``out`` (created when absent; re-runs skip done objects).

    Each file becomes one object named after its file stem. ``relabel`` re-labels the transforms
    with our simulator (``protocol`` names its protocol unless the callable returns one). With
    ``keep_going`` a file that fails is recorded as ``failed`` in the catalog instead of stopping.
    Files are converted one at a time, in ``workers`` processes without ``relabel`` (default one
    per CPU; the simulator runs in this process), and recorded in file order. ``progress(line)``
    after each file; ``on_progress(files_done, files, grasps_done)`` for a progress line. A run
    killed outright leaves finished objects done and the rest pending: running it again goes on
    (its temporary files are removed).
    """
    files = [Path(f) for f in files]
    if not files:
        raise DatasetError("no ACRONYM files given")
    for f in files:
        if not f.is_file():
            raise DatasetError(f"{f}: no such file")
    names = [safe_name(f.stem) for f in files]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise DatasetError(f"several files map to the object name {sorted(dup)[0]!r}; import them separately")
    with Dataset.create(out) as ds:
        for folder in ("meshes", "grasps"):
            remove_dead_temp_files(ds.root / folder)
        rep = Report(out=Path(out))
        tasks = _import_tasks(ds, files, names, mesh_root, protocol, source, rep)
        n = 1 if relabel is not None else resolve_workers(workers, len(tasks))
        for i, (task, res) in enumerate(zip(tasks, ordered_map(partial(_convert_one, relabel=relabel), tasks, n))):
            _record(ds, task, res, keep_going, rep, progress)
            if on_progress:
                on_progress(i + 1, len(tasks), rep.grasps)
    return rep


def sim_relabeler(
    protocol: str = DEFAULT_PROTOCOL,
    *,
    threads: int | None = None,
    seed: int = 0,
    dr: int | None = None,
    on_chunk: Callable[[int, int, int], None] | None = None,
    chunk: int = 100,
) -> Relabel:
    """A ``relabel`` callable backed by qdgset's MuJoCo evaluator (imported lazily, on first use).

    ``dr`` overrides the protocol's number of domain-randomised re-trials per success (0: none).
    Poses are evaluated in slices of ``chunk`` (outcomes do not depend on the slicing: re-trial
    noise is drawn per seed, pose and re-trial); ``on_chunk(poses_done, poses, trials_done)`` is
    called after each, for a progress display.
    """

    def relabel(mesh_path: Path, transforms: np.ndarray, mass: float | None) -> dict[str, Any]:
        try:  # here: the simulator loads only when a dataset is re-labelled
            from qdgset.objects.prepare import prepare_object
            from qdgset.sim.protocol import get_protocol
            from qdgset.sim.trial import Evaluator
        except ImportError as exc:
            raise DatasetError(
                f"--relabel needs qdgset's evaluator (qdgset.sim.trial), which is not available here ({exc})"
            ) from exc
        proto = get_protocol(protocol)
        obj = prepare_object(mesh_path, mass=mass)
        ev = Evaluator(obj, protocol=proto, threads=int(threads or 1))
        n = len(transforms)
        step = max(1, int(chunk))
        parts = []
        trials_done = 0
        for a in range(0, max(n, 1), step):
            res = ev.evaluate(transforms[a:a + step], seed=seed, dr_trials=dr)
            parts.append(res)
            t = getattr(res, "trials", None)
            trials_done += int(np.sum(t)) if t is not None else len(transforms[a:a + step])
            if on_chunk is not None:
                on_chunk(min(a + step, n), n, trials_done)
        out: dict[str, Any] = {}
        for k in LABEL_KEYS + OPTIONAL_LABEL_KEYS + ("trials",):
            vals = [getattr(r, k, None) for r in parts]
            if all(v is not None for v in vals):
                out[k] = np.concatenate([np.asarray(v).reshape(len(np.asarray(v)), *np.shape(v)[1:]) for v in vals])
        out.pop("trials", None)
        record = evaluation_record(TrialResults.concatenate(parts), proto, ev.gripper, engine="mujoco", seed=seed,
                                   dr_trials=proto.dr_trials if dr is None else dr, robust_k=ev.robust_k,
                                   elapsed_s=0.0, unstable_rollouts=ev.unstable_rollouts,
                                   decomposition=obj.decomposition)
        out.update({k: getattr(record, k) for k in RELABEL_RECORD_FIELDS})
        out.update(object_mass=obj.mass, object_com=obj.com, object_density=obj.density, object_friction=obj.friction)
        return out

    return relabel
