"""Worker-side tasks: search a core object, or bootstrap an augmented one from its core's grasps.

A task gets an :class:`~qdgset.pipeline.objecttask.ObjectTask` (built by the driver from the
catalog row with :func:`~qdgset.pipeline.objecttask.object_task`, so a task depends on nothing but
the catalog and the files it names) and returns a plain dict; it never touches the catalog (the
driver is its only writer) and never raises: a failure comes back as ``{"ok": False, "error": ...}``.
Its grasp file's ``run/`` is the run record (:func:`qdgset.dataset.runrecord.search_record`) with
the task itself as ``run/task``.

Output: ``grasps/<name>.h5`` — a deterministic name. The file is written to a temporary file in the
same folder (fsynced) and *published* with ``os.link`` (create-if-absent, atomic): the first
completion wins and a duplicate one (a task retried after its worker was lost, a task left running
by a killed driver) finds the file there and leaves it alone. Since names, seeds and so contents
are deterministic, whichever copy wins is the same grasps. A file already there when a task starts
(its driver died after the file was published but before the catalog said so) is reused instead of
searched again, after checking that it was made with the same settings.
"""

from __future__ import annotations

import functools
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
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.graspfile import GraspSet, ObjectInfo, file_sha256, read_grasp_file, write_grasp_file
from qdgset.dataset.runrecord import gripper_fields, hand_block, search_record
from qdgset.dataset.views import VIEWS_DIR, render_object_views, views_match
from qdgset.objects.decompose import convex_parts
from qdgset.objects.prepare import PreparedObject, prepare_augmented, prepare_object
from qdgset.observe.views import ViewSettings
from qdgset.pipeline.registration import GRASPS_DIR, error_text, load_dataset_mesh
from qdgset.pipeline.objecttask import ObjectTask, object_task
from qdgset.pipeline.progress import task_progress_path, write_task_progress
from qdgset.pipeline.searching import run_object_search, search_result_grasps
from qdgset.pipeline.bootstrap import PAPER_VARIANT, core_search_cost, parse_variant, plan_transfer, run_transfer
from qdgset.search.methods import get_method
from qdgset.search.records import SearchResult
from qdgset.search.spaces import make_space
from qdgset.sim.engine import TrialEngine
from qdgset.sim.engines import engine_protocol_id, make_engine

__all__ = ["ObjectTask", "object_task", "run_object", "prepare_for_task", "grasp_file_matches", "publish", "grasp_rel"]


def worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def grasp_rel(name: str) -> str:
    return f"{GRASPS_DIR}/{name}.h5"


class ObjectTimeout(Exception):
    """Raised inside a task that ran past its ``timeout_s`` (``[limits] object_timeout_s``)."""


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


@functools.lru_cache(maxsize=2)
def _prior_model(path: str, sha256: str | None) -> Any:
    """A worker reads a prior's model file once; it must still be the file the job was configured with."""
    from qdgset.learn.model import load_model  # lazy: scikit-learn loads only in a job with a prior

    if sha256 is not None and file_sha256(path) != sha256:
        raise DatasetError(f"{path}: the prior's model file changed since the job was configured "
                           "(a dataset is made with one model; restore it or start a new dataset)")
    return load_model(path)


def run_object(task: ObjectTask) -> dict:
    """Search (core) or bootstrap (augmented) one object and publish its grasp file (see module doc)."""
    t0 = time.perf_counter()
    ppath = task_progress_path(task.root_path / GRASPS_DIR, task.name)
    try:
        with _alarm(task.timeout_s):
            out = _ObjectRun(task, t0, ppath).run()
    except ObjectTimeout:
        out = {"ok": False, "name": task.name, "error": timeout_message(task.timeout_s), "timed_out": True}
    except Exception as exc:  # one object's failure is a result, never an exception
        out = {"ok": False, "name": task.name, "error": error_text(exc), "traceback": traceback.format_exc(limit=8)}
    finally:
        try:
            ppath.unlink()
        except OSError:
            pass
    out.update(name=task.name, worker=worker_id(), task_s=time.perf_counter() - t0)
    return out


class _ObjectRun:
    """One task's steps: reuse a published file, or prepare the object, search it (a core object) or
    bootstrap it from its core's grasps (an augmentation), and publish the grasp file."""

    def __init__(self, task: ObjectTask, t0: float, progress_path: Path | None) -> None:
        self.task = task
        self.t0 = t0
        self.progress_path = progress_path
        self.deadline = t0 + task.timeout_s if task.timeout_s > 0 else None
        self.protocol_id = engine_protocol_id(task.settings.protocol, task.settings.gripper)
        self.final = task.root_path / grasp_rel(task.name)
        self.prior: dict | None = None  # what the learned bootstrap chose (run/prior), where there is one

    def run(self) -> dict:
        task = self.task
        if self.final.is_file() and grasp_file_matches(self.final, task, self.protocol_id):
            return {"ok": True, "grasp_file": grasp_rel(task.name), "reused": True, "published": False,
                    "views": self._views()}
        obj = prepare_for_task(task)
        ev = make_engine(obj, task.settings.gripper, task.settings.protocol, threads=1, robust_k=task.settings.robust_k)
        self.final.parent.mkdir(parents=True, exist_ok=True)
        if task.core is None:
            result, transfer = self._search(ev), None
        else:
            result, transfer = self._bootstrap(ev)
        grasps = self._grasp_set(obj, ev, result, transfer)
        published = self._publish(grasps)
        return {"ok": True, "grasp_file": grasp_rel(task.name), "reused": False, "published": published,
                "counts": grasps.counts(), "evaluations_total": int(result.counters.evaluations_total),
                "transfer": transfer, "unstable_rollouts": int(result.counters.unstable_rollouts),
                "views": self._views()}

    def _views(self) -> dict | None:
        """The object's camera views (``[observations]``): reused where a file of the same settings
        and mesh is there, else rendered and published atomically; the catalog columns recording them."""
        obs = self.task.settings.observations
        if not obs:
            return None
        settings = ViewSettings.from_dict(obs)
        task = self.task
        rel = f"{VIEWS_DIR}/{task.name}.h5"
        path = task.root_path / rel
        if path.is_file() and views_match(path, settings, task.mesh_sha256):
            return {"views_file": rel, "views": settings.views, "views_sha256": file_sha256(path)}
        return render_object_views(task.root_path, task.name, task.mesh_file, grasp_rel(task.name), settings,
                                   task.mesh_sha256)

    def on_generation(self, rep: Any) -> None:
        """Per generation: stop past the time limit; write the live counts the driver shows."""
        if self.deadline is not None and time.perf_counter() > self.deadline:
            raise ObjectTimeout()
        if self.progress_path is not None:
            write_task_progress(self.progress_path, trials=int(rep.evaluations_total), robust=int(rep.robust),
                                successful=int(rep.successful))

    def _search(self, ev: TrialEngine) -> SearchResult:
        """A core object's search; with a prior, its generation 0 is the model's choice (docs/learning.md)."""
        s = self.task.settings
        init = wrap = None
        if s.prior:
            from qdgset.search.prior import PriorFilter, prior_population  # lazy: as _prior_model

            model = _prior_model(s.prior, s.prior_sha256)
            init, info = prior_population(model, ev, s.method, candidates=s.prior_candidates, size=s.batch_size, seed=s.seed)
            self.prior = {"model": s.prior, **info}
            if s.prior_filter:
                filt: list[PriorFilter] = []

                def wrap(scheduler):  # the search's scheduler, screened by the model (kept to read its cost)
                    filt.append(PriorFilter(scheduler, model, ev, factor=s.prior_filter))
                    return filt[-1]
        res = run_object_search(ev, s.method, budget=s.budget, seed=s.seed, batch_size=s.batch_size,
                                robust_k=s.robust_k, final_dr=s.final_dr, initial_genomes=init,
                                progress=self.on_generation, offspring_filter=wrap)
        if wrap is not None:
            self.prior.update(filter=s.prior_filter, filter_cpu_s=filt[-1].cpu_s, filter_scored=filt[-1].scored)
        return res

    def _bootstrap(self, ev: TrialEngine) -> tuple[SearchResult, dict]:
        """The core's success archive carried onto this augmentation by the task's transfer variant
        (:mod:`qdgset.pipeline.bootstrap`), evaluated as generation 0, then stopped or searched on."""
        task, s = self.task, self.task.settings
        root = task.root_path
        core_file = read_grasp_file(root / task.core.grasp_file)
        cg = core_file.success_archive()
        d = task.deformation
        variant = parse_variant(s.transfer_variant or PAPER_VARIANT)
        need_mesh = d.center is None or variant.centre or variant.depth  # older rows store no centre
        core_mesh = load_dataset_mesh(root / task.core.mesh_file) if need_mesh else None
        center = d.center_for(core_mesh.bounds if core_mesh is not None else None)
        decode = None
        if variant.mapping == "genome":
            decode = make_space(get_method(s.method).space, ev.obj, gripper=ev.gripper).to_poses
        plan = plan_transfer(cg.transforms, cg.labels, factors=d.factors, center=center, gripper=ev.gripper,
                             variant=variant, core_mesh=core_mesh, mesh=ev.obj.mesh, collides=ev.collides,
                             core_genomes=cg.genomes, decode=decode,
                             stop_cost=core_search_cost(core_file.run, int(np.sum(cg.labels["robust"]))))
        return run_transfer(ev, s.method, plan, budget=s.budget if variant.search else 0, seed=s.seed,
                            batch_size=s.batch_size, robust_k=s.robust_k, final_dr=s.final_dr,
                            continue_budget=0 if variant.search else s.budget, threshold=s.transfer_threshold,
                            progress=self.on_generation)

    def _grasp_set(self, obj: Any, ev: TrialEngine, result: SearchResult, transfer: dict | None) -> GraspSet:
        task, s = self.task, self.task.settings
        extra: dict[str, Any] = {"task": task.to_json()}
        if self.prior is not None:
            extra["prior"] = self.prior
        if task.core is not None:
            extra.update(core_object=task.core.name, augmentation=np.asarray(task.deformation.linear, dtype=float),
                         bootstrap_from=task.core.name, transfer=json.dumps(transfer, sort_keys=True))
        record = search_record(result, ev.gripper, elapsed_s=time.perf_counter() - self.t0, budget=s.budget,
                               keep=s.keep, decomposition=obj.decomposition, source=task.source,
                               settings_hash=s.settings_hash, extra=extra)
        rows = search_result_grasps(result, keep=s.keep)
        return GraspSet(
            transforms=rows["transforms"], labels=rows["labels"],
            obj=ObjectInfo.from_prepared(obj, task.mesh_file, sha256=task.mesh_sha256, name=task.name),
            run=record.attrs(), genomes=rows["genomes"], **gripper_fields(ev.gripper),
            hand=hand_block(ev, rows["transforms"]),
        )

    def _publish(self, grasps: GraspSet) -> bool:
        tmp = temp_path(self.final, tag=".part")
        try:
            write_grasp_file(tmp, grasps, mesh_path=self.task.root_path / self.task.mesh_file)
            return publish(tmp, self.final, self.task, self.protocol_id)
        finally:
            if tmp.exists():
                tmp.unlink()


def prepare_for_task(task: ObjectTask) -> PreparedObject:
    """The PreparedObject of a task: the stored mesh; an augmentation's convex parts are its core's
    parts mapped through ``D`` about the centre (an affine map keeps parts convex, and no second
    convex decomposition is needed)."""
    root = task.root_path
    s = task.settings
    mesh_path = root / task.mesh_file
    mesh = load_dataset_mesh(mesh_path)
    friction = 1.0 if s.friction is None else float(s.friction)  # 0 (frictionless) is a setting, not "unset"
    density = float(s.density) if task.mass is None and s.density is not None else None
    if task.core is None:
        kw = {} if density is None else {"density": density}
        obj = prepare_object(mesh, mass=task.mass, name=task.name, friction=friction, **kw)
        obj.mesh_path = str(mesh_path)
        return obj
    core_mesh = load_dataset_mesh(root / task.core.mesh_file)
    parts, method = convex_parts(core_mesh, method="auto")
    d = task.deformation
    return prepare_augmented(
        mesh, parts, d.factors, d.center_for(core_mesh.bounds), mass=task.mass, density=density,
        friction=friction, name=task.name, core_decomposition=method, mesh_path=str(mesh_path),
    )


def grasp_file_matches(path: Path, task: ObjectTask, protocol_id: str) -> bool:
    """True where ``path`` is a readable grasp file made for this task (same seed, method, settings)."""
    try:
        g = read_grasp_file(path)
    except (DatasetError, OSError, ValueError):
        return False
    run, s = g.run, task.settings
    return (
        int(run.get("seed", -1)) == int(s.seed)
        and run.get("method") == s.method
        and run.get("protocol") == protocol_id
        and str(run.get("settings_hash", "")) == str(s.settings_hash)
        and g.obj.sha256 in (None, task.mesh_sha256)
    )


def publish(tmp: Path, final: Path, task: ObjectTask, protocol_id: str) -> bool:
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
            if grasp_file_matches(final, task, protocol_id):
                return False
            try:
                final.unlink()  # stale or corrupt: not a result of this task
            except FileNotFoundError:
                pass
        except OSError:  # a file system without hard links: atomic replace instead
            if final.exists() and grasp_file_matches(final, task, protocol_id):
                return False
            os.replace(tmp, final)
            fsync_dir(final.parent)
            return True
    raise RuntimeError(f"{final}: could not publish the grasp file")
