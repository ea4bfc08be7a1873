"""Worker-side tasks: search a core object, or bootstrap an augmented one from its core's grasps.

A task gets a plain dict (:func:`object_task`, built by the driver from the catalog row, so a task
depends on nothing but the catalog and the files it names) and returns a plain dict; it never
touches the catalog (the driver is its only writer) and never raises: a failure comes back as
``{"ok": False, "error": ...}``.

Output: ``grasps/<name>.h5`` — a deterministic name. The file is written to a temporary file in the
same folder (fsynced) and *published* with ``os.link`` (create-if-absent, atomic): the first
completion wins and a duplicate one (a task retried after its worker was lost, a task left running
by a killed driver) finds the file there and leaves it alone. Since names, seeds and so contents
are deterministic, whichever copy wins is the same grasps. A file already there when a task starts
(its driver died after the file was published but before the catalog said so) is reused instead of
searched again, after checking that it was made with the same settings.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import threading
import time
import traceback
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.atomic import fsync_dir, temp_path
from qdgset.pipeline.objects import GRASPS_DIR, load_dataset_mesh


def worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def grasp_rel(name: str) -> str:
    return f"{GRASPS_DIR}/{name}.h5"


def object_task(rec: Any, root: Path, core: Any | None = None) -> dict:
    """The task dict of catalog record ``rec`` (``core``: the record of its core object, done)."""
    extra = rec.extra
    spec = {
        "name": rec.name,
        "root": str(Path(root).resolve()),
        "mesh_file": rec.mesh_file,
        "mesh_sha256": rec.mesh_sha256,
        "mass": rec.mass,
        "source": rec.source,
        "method": rec.method,
        "budget": rec.budget,
        "seed": rec.seed,
        "protocol": rec.protocol,
        "dr_trials": int(extra.get("dr_trials", 3)),
        "batch_size": int(extra.get("batch_size", 500)),
        "keep": extra.get("keep", "archive+negatives"),
        "density": extra.get("density"),
        "friction": float(extra.get("friction", 1.0) if extra.get("friction") is not None else 1.0),
        "transfer_threshold": int(extra.get("transfer_threshold", 500)),
        "quality_trials": int(extra.get("quality_trials") or 0),
        "settings_hash": extra.get("settings_hash", ""),
        "gripper": extra.get("gripper"),
        "core": None,
    }
    if rec.core_object is not None:
        if core is None or core.grasp_file is None:
            raise ValueError(f"{rec.name}: its core object {rec.core_object!r} has no grasp file")
        aug = extra.get("augmentation") or {}
        spec["core"] = {
            "name": core.name,
            "mesh_file": core.mesh_file,
            "grasp_file": core.grasp_file,
            "mass": core.mass,
        }
        spec["augmentation"] = {
            "index": rec.augmentation_index,
            "factors": aug.get("factors") or np.diag(rec.augmentation).tolist(),
            "center": aug.get("center"),
            "linear": rec.augmentation.tolist(),
        }
        spec["continue_budget"] = int(rec.budget or 0)
    return spec


class ObjectTimeout(Exception):
    """Raised inside a task that ran past ``spec["timeout_s"]`` (``[limits] object_timeout_s``)."""


def timeout_message(timeout_s: float) -> str:
    return f"timed out: still running after {timeout_s:g} s (limits.object_timeout_s), stopped"


@contextmanager
def _alarm(timeout_s: float):
    """SIGALRM raises ObjectTimeout after ``timeout_s`` (main thread of a POSIX process only; the
    search's per-generation check covers the other cases, the driver's kill the stuck ones)."""
    usable = timeout_s > 0 and hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()
    if not usable:
        yield
        return

    def fire(_sig, _frame):
        raise ObjectTimeout()

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, float(timeout_s))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)


def run_object(spec: dict) -> dict:
    """Search (core) or bootstrap (augmented) one object and publish its grasp file (see module doc)."""
    from qdgset.pipeline.progress import task_progress_path

    t0 = time.perf_counter()
    name = spec["name"]
    timeout = float(spec.get("timeout_s") or 0.0)
    ppath = task_progress_path(Path(spec["root"]) / GRASPS_DIR, name)
    try:
        with _alarm(timeout):
            out = _run(spec, t0, ppath)
    except ObjectTimeout:
        out = {"ok": False, "name": name, "error": timeout_message(timeout), "timed_out": True}
    except Exception as exc:  # one object's failure is a result, never an exception
        from qdgset.pipeline.objects import error_text

        out = {"ok": False, "name": name, "error": error_text(exc), "traceback": traceback.format_exc(limit=8)}
    finally:
        try:
            ppath.unlink()
        except OSError:
            pass
    out.update(name=name, worker=worker_id(), task_s=time.perf_counter() - t0)
    return out


def _run(spec: dict, t0: float, progress_path: Path | None = None) -> dict:
    from qdgset.dataset.graspfile import GraspSet, ObjectInfo, write_grasp_file
    from qdgset.pipeline.searching import run_object_search, search_result_grasps
    from qdgset.pipeline.transfer import transfer_poses, transfer_summary
    from qdgset.sim.protocol import get_protocol
    from qdgset.sim.trial import Evaluator

    root = Path(spec["root"])
    name = spec["name"]
    final = root / grasp_rel(name)
    protocol = get_protocol(spec["protocol"])
    if _reusable(final, spec, protocol.id):
        return {"ok": True, "grasp_file": grasp_rel(name), "reused": True, "published": False}

    timeout = float(spec.get("timeout_s") or 0.0)
    deadline = t0 + timeout if timeout > 0 else None

    def on_generation(rep: Any) -> None:
        if deadline is not None and time.perf_counter() > deadline:
            raise ObjectTimeout()
        if progress_path is not None:
            from qdgset.pipeline.progress import write_task_progress

            write_task_progress(progress_path, trials=int(rep.evaluations_total), robust=int(rep.robust),
                                successful=int(rep.successful))

    obj = prepare_for_task(spec)
    k = int(spec["dr_trials"])
    qk = int(spec.get("quality_trials") or 0)
    ev = Evaluator(obj, protocol=protocol, threads=1, robust_k=k, gripper=spec.get("gripper"))
    core = spec.get("core")
    transfer = None
    final.parent.mkdir(parents=True, exist_ok=True)
    if core is None:
        result = run_object_search(
            ev, spec["method"], budget=int(spec["budget"]), seed=int(spec["seed"]), batch_size=int(spec["batch_size"]),
            robust_k=k, final_dr=qk, progress=on_generation,
        )
    else:
        from qdgset.dataset.graspfile import read_grasp_file

        cg = read_grasp_file(root / core["grasp_file"]).success_archive()
        aug = spec["augmentation"]
        center = aug["center"]
        if center is None:  # older rows: the centre of the core's bounding box
            center = 0.5 * np.sum(load_dataset_mesh(root / core["mesh_file"]).bounds, axis=0)
        poses = transfer_poses(cg.transforms, aug["factors"], center)
        result = run_object_search(
            ev,
            spec["method"],
            budget=max(1, len(poses) * (1 + max(k, qk))),
            seed=int(spec["seed"]),
            batch_size=int(spec["batch_size"]),
            robust_k=k,
            initial_poses=poses if len(poses) else np.zeros((0, 4, 4)),
            continue_budget=int(spec.get("continue_budget", 0)),
            final_dr=qk,
            progress=on_generation,
        )
        gen0 = result.samples["generation"] == 0
        transfer = transfer_summary(result.samples["labels"]["success"][gen0], len(poses), spec["transfer_threshold"])
    rows = search_result_grasps(result, keep=spec["keep"])
    run = {
        "method": rows["method"],
        "protocol": rows["protocol"],
        "seed": int(spec["seed"]),
        "evaluations_total": rows["evaluations_total"],
        "evaluations_valid_first": rows["evaluations_valid_first"],
        "elapsed_s": time.perf_counter() - t0,
        "source": spec.get("source") or "",
        "budget": int(spec["budget"] or 0),
        "dr_trials": k,
        "quality_trials": qk if qk else k,
        "keep": spec["keep"],
        "settings_hash": spec.get("settings_hash", ""),
        "protocol_settings": rows["protocol_json"],
        "search_counters": json.dumps(rows["counters"], sort_keys=True),
        "archive_stats": json.dumps(rows["stats"], sort_keys=True, default=float),
        "history": rows["history"],  # per-generation counts: the report's sample-efficiency curves
        "decomposition": obj.decomposition,
    }
    if ev.gripper.name != "panda":  # Panda files stay as they were
        run.update(gripper=ev.gripper.name, gripper_json=ev.gripper.to_json())
    if core is not None:
        run.update(
            core_object=core["name"],
            augmentation=np.asarray(spec["augmentation"]["linear"], dtype=float),
            bootstrap_from=core["name"],
            transfer=json.dumps(transfer, sort_keys=True),
        )
    mesh_path = root / spec["mesh_file"]
    gs = GraspSet(
        transforms=rows["transforms"],
        labels=rows["labels"],
        obj=ObjectInfo(
            file=spec["mesh_file"],
            scale=1.0,
            mass=obj.mass,
            com=obj.com,
            density=obj.density,
            friction=obj.friction,
            name=name,
            sha256=spec.get("mesh_sha256"),
        ),
        run=run,
        genomes=rows["genomes"],
        gripper_type=ev.gripper.acronym_type,
        gripper_configuration=round(ev.gripper.max_opening, 9),
    )
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(final, tag=".part")
    try:
        write_grasp_file(tmp, gs, mesh_path=mesh_path)
        published = publish(tmp, final, spec, protocol.id)
    finally:
        if tmp.exists():
            tmp.unlink()
    c = gs.counts()
    return {
        "ok": True,
        "grasp_file": grasp_rel(name),
        "reused": False,
        "published": published,
        "counts": c,
        "evaluations_total": rows["evaluations_total"],
        "transfer": transfer,
    }


def prepare_for_task(spec: dict) -> Any:
    """The PreparedObject of a task: the stored mesh; an augmentation's convex parts are its core's
    parts mapped through ``D`` about the centre (an affine map keeps parts convex, and no second
    convex decomposition is needed)."""
    from qdgset.objects.prepare import prepare_object

    root = Path(spec["root"])
    mesh = load_dataset_mesh(root / spec["mesh_file"])
    friction = spec.get("friction")
    kw = {"friction": 1.0 if friction is None else float(friction)}  # 0 (frictionless) is a setting, not "unset"
    if spec.get("mass") is None and spec.get("density") is not None:
        kw["density"] = float(spec["density"])
    core = spec.get("core")
    if core is None:
        obj = prepare_object(mesh, mass=spec.get("mass"), name=spec["name"], **kw)
        obj.mesh_path = str(root / spec["mesh_file"])
        return obj
    from qdgset.objects.decompose import convex_parts
    from qdgset.objects.prepare import prepare_augmented

    core_mesh = load_dataset_mesh(root / core["mesh_file"])
    parts, method = convex_parts(core_mesh, method="auto")
    aug = spec["augmentation"]
    center = aug["center"] if aug.get("center") is not None else 0.5 * np.sum(core_mesh.bounds, axis=0)
    return prepare_augmented(
        mesh, parts, aug["factors"], center, mass=spec.get("mass"), density=kw.get("density"),
        friction=kw["friction"], name=spec["name"], core_decomposition=method, mesh_path=str(root / spec["mesh_file"]),
    )


def grasp_file_matches(path: Path, spec: dict, protocol_id: str) -> bool:
    """True where ``path`` is a readable grasp file made for this task (same seed, method, settings)."""
    from qdgset.dataset.errors import DatasetError
    from qdgset.dataset.graspfile import read_grasp_file

    try:
        g = read_grasp_file(path)
    except (DatasetError, OSError, ValueError):
        return False
    run = g.run
    return (
        int(run.get("seed", -1)) == int(spec["seed"])
        and run.get("method") == spec["method"]
        and run.get("protocol") == protocol_id
        and str(run.get("settings_hash", "")) == str(spec.get("settings_hash", ""))
        and g.obj.sha256 in (None, spec.get("mesh_sha256"))
    )


def _reusable(final: Path, spec: dict, protocol_id: str) -> bool:
    return final.is_file() and grasp_file_matches(final, spec, protocol_id)


def publish(tmp: Path, final: Path, spec: dict, protocol_id: str) -> bool:
    """Give ``tmp`` the name ``final`` unless a good copy is there already; True if this one won.

    ``os.link`` fails when ``final`` exists, so two completions of one task cannot both publish;
    a file there that is unreadable or from other settings (a stale leftover) is replaced.
    """
    for _ in range(3):
        try:
            os.link(tmp, final)
            fsync_dir(final.parent)
            return True
        except FileExistsError:
            if grasp_file_matches(final, spec, protocol_id):
                return False
            try:
                final.unlink()  # stale or corrupt: not a result of this task
            except FileNotFoundError:
                pass
        except OSError:  # a file system without hard links: atomic replace instead
            if final.exists() and grasp_file_matches(final, spec, protocol_id):
                return False
            os.replace(tmp, final)
            fsync_dir(final.parent)
            return True
    raise RuntimeError(f"{final}: could not publish the grasp file")
