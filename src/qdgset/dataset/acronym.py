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
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.dataset.errors import DatasetError
from qdgset.dataset.folder import Dataset
from qdgset.dataset.graspfile import (
    LABEL_KEYS,
    OPTIONAL_LABEL_KEYS,
    GraspSet,
    ObjectInfo,
    open_h5,
    read_str,
)
from qdgset.dataset.ops import Report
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


def _import_one(ds: Dataset, f: Path, name: str, mesh_root: str | os.PathLike | None, relabel: Relabel | None,
                protocol: str | None, source: str, rep: Report, progress: Callable[[str], None] | None) -> None:
    """Import one ACRONYM file as object ``name`` of ``ds`` (its mesh copied, scale baked in)."""
    import trimesh

    a = read_acronym_file(f)
    _check_rigid(f, a.transforms)
    src_mesh = resolve_acronym_mesh(a, mesh_root)
    extra = {"acronym_file": str(f.resolve()), "acronym_mesh": a.mesh_file, "acronym_scale": a.scale}
    mass = None if math.isnan(a.mass) else a.mass
    if a.scale != 1.0:
        try:
            m = trimesh.load(str(src_mesh), force="mesh", process=False)
        except Exception as exc:  # trimesh raises many kinds
            raise DatasetError(f"{src_mesh}: not a readable mesh ({exc})") from exc
        m.apply_scale(a.scale)
        mesh: Any = m
    else:
        mesh = src_mesh
    rec = ds.add_mesh(name, mesh, source=source, source_path=str(f.resolve()), mass=mass, extra=extra)
    t0 = time.perf_counter()
    extra_run = {"acronym_file": str(f.resolve()), "acronym_scale": a.scale}
    obj_updates: dict[str, Any] = {}
    if relabel is None:
        labels = labels_from_acronym(a.object_in_gripper)
        record = RunRecord(method="acronym-import", protocol=ACRONYM_PROTOCOL, protocol_settings="{}", seed=-1,
                           evaluations_total=0, evaluations_valid_first=0, elapsed_s=0.0, engine="flex",
                           source=source, extra=extra_run)
    else:
        res = dict(relabel(ds.mesh_path(name), a.transforms.copy(), mass))
        obj_updates = {k[len("object_"):]: res.pop(k) for k in list(res) if k.startswith("object_")}
        labels = {k: res.pop(k) for k in LABEL_KEYS + OPTIONAL_LABEL_KEYS if k in res}
        missing = [k for k in LABEL_KEYS if k not in labels]
        if missing:
            raise DatasetError(f"relabel returned no {missing} for {f}")
        if (res.get("protocol") or protocol) is None:
            raise DatasetError("relabel needs a protocol name (pass protocol= or return 'protocol')")
        n_dr = int(np.sum(labels.get("dr_trials", 0)))
        record = RunRecord(
            method="acronym-relabel", protocol=str(res.get("protocol") or protocol),
            protocol_settings=str(res.get("protocol_settings") or "{}"), seed=int(res.get("seed", -1)),
            evaluations_total=int(res.get("evaluations_total", len(a.transforms) + n_dr)),
            evaluations_valid_first=int(res.get("evaluations_valid_first",
                                                np.sum(np.asarray(labels["valid"]) > 0))),
            elapsed_s=0.0, engine=str(res.get("engine", "mujoco")), robust_k=int(res.get("robust_k", 0)),
            final_dr=int(res.get("final_dr", 0)), search_counters=dict(res.get("search_counters") or {}),
            decomposition=str(res.get("decomposition", "")), source=source, extra=extra_run,
        )
    record.elapsed_s = time.perf_counter() - t0
    run = record.attrs()
    g = GraspSet(
        transforms=a.transforms,
        labels=labels,
        obj=ObjectInfo(**{**dict(file=".", scale=1.0, mass=a.mass, com=a.com, density=a.density,
                                     friction=a.friction), **obj_updates}),
        run=run,
        extra_qualities={"acronym/object_in_gripper": a.object_in_gripper},
    )
    rec = ds.write_grasps(name, g)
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
) -> Report:
    """Import ACRONYM grasp files into the dataset ``out`` (created when absent; re-runs skip done objects).

    Each file becomes one object named after its file stem. ``relabel`` re-labels the transforms
    with our simulator (``protocol`` names its protocol unless the callable returns one). With
    ``keep_going`` a file that fails is recorded as ``failed`` in the catalog instead of stopping.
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
        rep = Report(out=Path(out))
        for f, name in zip(files, names):
            if name in ds.catalog and ds.catalog.get(name).status == "done":
                rep.skipped.append((name, "already imported"))
                continue
            try:
                _import_one(ds, f, name, mesh_root, relabel, protocol, source, rep, progress)
            except DatasetError as exc:
                if not keep_going:
                    raise
                if name in ds.catalog:
                    ds.catalog.mark_failed(name, str(exc))
                rep.skipped.append((name, "failed"))
                rep.notes.append(str(exc))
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
