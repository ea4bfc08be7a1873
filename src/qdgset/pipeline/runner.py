"""The driver of ``qdgset generate``: the catalog drives everything; the driver is its only writer.

1. Lock the dataset folder (one driver at a time, :mod:`qdgset.pipeline.lock`), check that it was
   made with the same result settings (:meth:`GenerateConfig.result_settings`), put ``running``
   rows left by a dead run back to ``pending``, drop stale temporary files.
2. Register: every source object not yet in the catalog is prepared by a worker
   (:func:`qdgset.pipeline.registration.prepare_entry`: mesh and K augmentations written atomically)
   and added with its augmentations in one transaction (idempotent); an unusable mesh is recorded as
   a failed object with its error, and the run goes on.
3. Work: claim objects (core objects first; an augmented object only once its core is done), hand
   each to the executor (:mod:`qdgset.pipeline.taskloop`), and on completion mark it done from its
   published grasp file (counts, checksum, provenance) or failed with the error. A task whose worker was lost is resubmitted
   (:data:`Executor.max_attempts`); a duplicate completion of an object already done is ignored.
   Augmentations of a failed core are marked failed.
4. Write ``run_summary.json`` in the dataset folder; build the report where asked and available
   (:mod:`qdgset.pipeline.summary`).

Killing the driver at any moment loses nothing: files are published atomically under deterministic
names, the catalog is only updated after, and a rerun reclaims the dead run's ``running`` rows,
reuses grasp files that were published but not yet recorded, and finishes the rest.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from qdgset.dataset.errors import DatasetError
from qdgset.dataset.folder import Dataset
from qdgset.dataset.graspfile import read_run_attrs, remove_stale_temp_files
from qdgset.errors import ConfigError
from qdgset.paths import check_output_dir
from qdgset.pipeline.config import GenerateConfig
from qdgset.pipeline.executors import make_executor
from qdgset.pipeline.lock import Held, dataset_lock
from qdgset.pipeline.registration import apply_rescaling, catalog_rows, entry_task, enumerate_objects, prepare_entry
from qdgset.pipeline.objecttask import object_task
from qdgset.pipeline.progress import RunProgress, read_task_progress, task_progress_path
from qdgset.pipeline.summary import (
    SUMMARY_NAME,
    RunStats,
    build_report_if_available,
    run_summary,
    utc_now,
    write_summary,
)
from qdgset.pipeline.taskloop import Task, TaskLoop
from qdgset.pipeline.tasks import grasp_file_matches, grasp_rel, run_object, timeout_message, worker_id
from qdgset.sim.engines import engine_protocol_id

META_SETTINGS = "generate_settings"
#: Seconds between two refreshes of the progress counters while objects are running.
SHOW_EVERY_S = 2.0
#: A task still running this long past 1.5 x its time limit is stopped by the driver.
HARD_TIMEOUT_GRACE_S = 30.0


def _remove_empty(root: Path) -> None:
    try:
        root.rmdir()
    except OSError:
        pass


def generate(
    cfg: GenerateConfig,
    out: str | os.PathLike,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    quiet: bool = False,
    retry_failed: bool = False,
    report: bool | None = None,
    executor: Any = None,
) -> dict:
    """Generate (or resume) the dataset ``out`` for ``cfg``; return the run summary (also written
    to ``out/run_summary.json``). See the module docstring for the steps."""

    # absolute: workers run elsewhere, and catalog paths are made relative to the folder
    root = Path(out).expanduser().resolve()
    if root.exists() and not root.is_dir():
        raise ConfigError(f"{root}: exists and is not a folder")

    t_start = time.time()
    started = utc_now()
    stats = RunStats()
    # Everything that can be refused is refused before the dataset folder is touched: a source
    # root that does not exist (or holds no object), an unwritable --out, a wrong --scheduler.
    source_entries = enumerate_objects(cfg)
    fresh = not root.exists()
    check_output_dir(root, create=False)
    ex = executor if executor is not None else make_executor(workers, scheduler)
    try:
        lock = dataset_lock(root)
        lock.__enter__()
    except BaseException:
        if executor is None:
            ex.close()
        if fresh:
            _remove_empty(root)
        raise
    with Held(lock):
        ds = None
        try:
            ds = Dataset.create(root)
            cat = ds.catalog
            _check_settings(cat, cfg, root)
        except BaseException:
            if ds is not None:
                ds.close()
            if executor is None:
                ex.close()
            raise
        with ds:
            summary = _run_steps(cfg, ds, ex, close_executor=executor is None, progress=progress, quiet=quiet,
                                 retry_failed=retry_failed, stats=stats, source_entries=source_entries,
                                 started=started, t_start=t_start)
    want_report = cfg.report if report is None else report
    if want_report:
        summary["report"] = build_report_if_available(root, quiet)
        write_summary(root / SUMMARY_NAME, summary)
    return summary


# --------------------------------------------------------------------------------------------
# steps


def _run_steps(cfg: GenerateConfig, ds: Dataset, ex: Any, *, close_executor: bool, progress: bool, quiet: bool,
               retry_failed: bool, stats: RunStats, source_entries: list, started: str, t_start: float) -> dict:
    """Steps 1 (the rest) to 4 in the locked, open dataset: clean up after a dead run, register,
    work, and write the run summary; returns it."""
    root, cat = ds.root, ds.catalog
    # Temporary files of a dead run: local workers die with their driver, so with local
    # processes every one is stale; tasks of a dead driver may still finish on a cluster.
    stale_after = 600.0 if ex.name == "dask" else 0.0
    for sub in ("grasps", "meshes"):
        if (root / sub).is_dir():
            remove_stale_temp_files(root / sub, older_than_s=stale_after)
    reclaimed = cat.requeue(statuses=("running",))
    retried = cat.requeue(statuses=("failed",)) if retry_failed else 0
    with RunProgress(progress, quiet=quiet) as prog:
        if reclaimed:
            prog.log(f"reclaimed {reclaimed} object(s) left running by an earlier run")
        if retried:
            prog.log(f"retrying {retried} failed object(s)")
        try:
            entries = _register(cfg, ds, ex, prog, stats, source_entries)
            _work(ds, ex, prog, stats, timeout_s=cfg.object_timeout_s)
        finally:
            # tasks still in flight after an interruption: back to pending (a kill skips this;
            # the next run reclaims them instead)
            cat.requeue(statuses=("running",))
            desc = ex.describe()
            if close_executor:
                ex.close()
    summary = run_summary(cfg, ds, stats, desc, started, t_start, reclaimed, entries)
    write_summary(root / SUMMARY_NAME, summary)
    return summary


def _check_settings(cat: Any, cfg: GenerateConfig, root: Path) -> None:
    want = cfg.result_settings()
    have = cat.get_meta(META_SETTINGS)
    if have is None:
        cat.set_meta(META_SETTINGS, want)
        return
    have_d = json.loads(have)
    # Catalogs written before protocols were stored as NAME@VERSION hold a bare name, which then
    # could only mean version 1.
    proto = have_d.get("protocol")
    if isinstance(proto, str) and "@" not in proto:
        have_d["protocol"] = f"{proto}@1"
    diff = [k for k in sorted(set(want) | set(have_d)) if want.get(k) != have_d.get(k)]
    if diff:
        detail = ", ".join(f"{k}: {have_d.get(k)!r} there, {want.get(k)!r} now" for k in diff[:5])
        raise ConfigError(
            f"{root} was generated with other settings ({detail}); resume it with the same config and seed, "
            "or generate into a new --out"
        )


def _register(cfg: GenerateConfig, ds: Any, ex: Any, prog: Any, stats: RunStats, entries: list) -> int:


    cat = ds.catalog
    entries = apply_rescaling(cfg, entries, {e.name for e in entries if e.name in cat}, prog.log)
    todo = []
    for e in entries:
        if e.name not in cat:
            todo.append(e)
        else:
            rec = cat.get(e.name)
            if rec.status == "pending" and rec.mesh_sha256 == "":  # a failed preparation being retried
                todo.append(e)
    if not todo:
        return len(entries)
    prog.update(done=0, total=len(todo), stage="meshes")
    loop = TaskLoop(ex, prepare_entry, key=lambda name, attempt: f"qdgset-prepare-{name}")
    queue = list(todo)
    done = 0

    def fill() -> None:
        while queue and loop.has_room():
            e = queue.pop(0)
            loop.submit(e.name, entry_task(e, cfg, ds.root))

    def failure(task: Task, exc: BaseException) -> dict:
        return {"ok": False, "name": task.name, "error": f"{type(exc).__name__}: {exc}"}

    def on_error(task: Task, exc: BaseException) -> dict | None:
        return None if ex.is_lost(exc) else failure(task, exc)

    def on_resubmit(task: Task, exc: BaseException) -> None:
        stats.resubmitted += 1

    def on_result(task: Task, res: dict) -> None:
        nonlocal done
        done += 1
        name = task.name
        if res.get("ok"):
            rows = catalog_rows(res["objects"], cfg)
            core = rows[0]
            if core["name"] in cat:  # a failed preparation, now fixed: fill its row in
                cols = {k: v for k, v in core.items() if k not in ("name", "extra")}
                cols["extra_json"] = json.dumps(core["extra"], sort_keys=True, default=str)
                cat.update(core["name"], **cols, error=None)
                cat.add_objects([r for r in rows[1:] if r["name"] not in cat])
            else:
                cat.add_objects(rows)
        else:
            _record_unusable(cat, cfg, name, task.arg, res.get("error", "unknown error"))
            stats.failed.append({"name": name, "stage": "prepare", "error": res.get("error")})
            prog.log(f"failed: {name}: {res.get('error')}")
        prog.update(done=done, total=len(todo), failed=len(stats.failed), running=len(loop.inflight))

    loop.run(fill=fill, on_result=on_result, on_error=on_error, give_up=failure, on_resubmit=on_resubmit)
    return len(entries)


def _record_unusable(cat: Any, cfg: GenerateConfig, name: str, task: dict, error: str) -> None:
    """A source object whose mesh cannot be prepared: a failed row with no mesh, and the error."""

    entry = task["entry"]
    if name not in cat:
        row = catalog_rows(
            [{"name": name, "mesh_file": f"meshes/{name}", "mesh_sha256": "", "source": entry.get("source"),
              "source_path": str(entry.get("path")), "mass": entry.get("mass"),
              "extra": {"kind": "core", "stage": "prepare", "category": entry.get("category")}}],
            cfg,
        )[0]
        cat.add_objects([row])
    cat.mark_failed(name, f"cannot prepare the mesh: {error}")


def _work(ds: Any, ex: Any, prog: Any, stats: RunStats, *, timeout_s: float = 0.0) -> None:
    """Step 3 of the module docstring: claim, run and record objects until none is left."""
    _WorkLoop(ds, ex, prog, stats, timeout_s).run()


class _WorkLoop:
    """The driver's work step: the callbacks of one :class:`TaskLoop` run, sharing the catalog, the
    progress display and the run's counters."""

    def __init__(self, ds: Any, ex: Any, prog: Any, stats: RunStats, timeout_s: float) -> None:
        self.ds, self.ex, self.prog, self.stats = ds, ex, prog, stats
        self.cat = ds.catalog
        self.timeout_s = float(timeout_s or 0.0)
        self.me = f"driver:{worker_id()}"
        self.loop = TaskLoop(ex, run_object, key=lambda name, attempt: f"qdgset-object-{name}-{attempt}")
        self.t_work = time.monotonic()
        self.trials_at_start = sum(int(r.evaluations or 0) for r in self.cat.objects(status="done"))
        self.grasps_dir = ds.root / "grasps"
        self.timed_out: set[str] = set()
        self.last_show = time.monotonic()

    def run(self) -> None:
        _backfill(self.cat)
        self.show()
        self.last_show = time.monotonic()
        self.loop.run(fill=self.fill, on_result=lambda task, res: _done(self.cat, task.name, res, self.stats, self.prog),
                      on_error=self.on_error, give_up=self.give_up, on_resubmit=self.on_resubmit,
                      on_empty=self.on_empty, before_wait=self.kill_stuck, on_idle=self.on_idle, after_round=self.show)

    def eta(self, trials: int) -> float | None:
        """Seconds left from the trial rate of this run: pending core objects cost their budget,
        augmented ones what the finished augmentations cost on average (a third of the budget
        before any is done)."""
        spent = trials - self.trials_at_start
        if spent <= 0:
            return None
        rows = self.cat.objects()
        augs = [int(r.evaluations or 0) for r in rows if r.core_object is not None and r.status == "done"]
        cores = [r for r in rows if r.core_object is None]
        budget = max((int(r.budget or 0) for r in cores), default=0)
        per_aug = (sum(augs) / len(augs)) if augs else budget / 3.0
        left = 0.0
        for r in rows:
            if r.status in ("pending", "running"):
                left += int(r.budget or 0) if r.core_object is None else per_aug
        live = trials - sum(int(r.evaluations or 0) for r in rows if r.status == "done")
        left = max(0.0, left - live)
        return (time.monotonic() - self.t_work) * left / spent

    def show(self) -> None:
        counts = self.cat.count_by_status()
        total = sum(counts.values())
        rows = [r for r in self.cat.summary() if r["status"] == "done"]
        trials = sum(int(r["evaluations"] or 0) for r in rows)
        robust = sum(int(r["robust"] or 0) for r in rows)
        for task in self.loop.inflight.values():  # what the running searches reported so far
            live = read_task_progress(task_progress_path(self.grasps_dir, task.name))
            trials += int(live.get("trials", 0))
            robust += int(live.get("robust", 0))
        self.prog.update(done=counts["done"] + counts["failed"], total=total, trials=trials, robust=robust,
                         failed=counts["failed"], running=len(self.loop.inflight), stage="objects",
                         eta_s=self.eta(trials))

    def kill_stuck(self) -> None:
        """A task past its time limit plus a grace period did not stop itself (stuck in one long
        native call): stop its worker, record it failed; the others are resubmitted as lost."""
        if self.timeout_s <= 0:
            return
        now = time.monotonic()
        for fut, task in self.loop.inflight.items():
            if task.started is None and (fut.running() or self.ex.name != "local"):
                task.started = now
        hard = self.timeout_s * 1.5 + HARD_TIMEOUT_GRACE_S
        stuck = [f for f, t in self.loop.inflight.items() if t.started is not None and not f.done()
                 and now - t.started > hard and t.name not in self.timed_out]
        if stuck and self.ex.kill(stuck):
            for f in stuck:
                task = self.loop.inflight[f]
                self.timed_out.add(task.name)
                self.prog.log(f"{task.name}: still running {now - task.started:.0f} s after its start "
                              f"(limits.object_timeout_s = {self.timeout_s:g}); its worker was stopped")

    def fill(self) -> None:
        cat = self.cat
        while self.loop.has_room():
            rec = cat.claim(self.me, wait_for_core=True)
            if rec is None:
                break
            core = cat.get(rec.core_object) if rec.core_object is not None else None
            try:
                task = object_task(rec, self.ds.root, core, timeout_s=self.timeout_s)
            except Exception as exc:  # noqa: BLE001 - a row the task cannot be built from
                cat.mark_failed(rec.name, f"{type(exc).__name__}: {exc}", worker=self.me)
                self.stats.failed.append({"name": rec.name, "stage": "task", "error": str(exc)})
                continue
            final = self.ds.root / grasp_rel(rec.name)
            # (with [observations] the task itself reuses the file and renders any views it lacks)
            if not task.settings.observations and final.is_file() \
                    and grasp_file_matches(final, task, engine_protocol_id(task.settings.protocol, task.settings.gripper)):
                # published by an earlier run that died before recording it
                _done(cat, rec.name, {"ok": True, "grasp_file": grasp_rel(rec.name), "reused": True, "worker": self.me},
                      self.stats, self.prog)
                self.show()
                continue
            self.loop.submit(rec.name, task)

    def on_empty(self) -> bool:
        if _fail_orphans(self.cat, self.stats, self.prog):
            self.show()
            return True
        return False

    def on_error(self, task: Task, exc: BaseException) -> dict | None:
        if task.name in self.timed_out:
            return {"ok": False, "name": task.name, "worker": None,
                    "error": timeout_message(self.timeout_s) + " (worker killed)"}
        if self.ex.is_lost(exc):
            return None
        return {"ok": False, "name": task.name, "error": f"{type(exc).__name__}: {exc}", "worker": None}

    def on_resubmit(self, task: Task, exc: BaseException) -> None:
        self.stats.resubmitted += 1
        self.prog.log(f"{task.name}: its worker was lost ({type(exc).__name__}); resubmitting (attempt {task.attempt + 1})")

    def give_up(self, task: Task, exc: BaseException) -> dict:
        return {"ok": False, "name": task.name, "worker": None,
                "error": f"worker lost {task.attempt} times while working on it ({type(exc).__name__}: {exc})"}

    def on_idle(self) -> None:
        if time.monotonic() - self.last_show >= SHOW_EVERY_S:
            self.show()
            self.last_show = time.monotonic()


def _done(cat: Any, name: str, res: dict, stats: RunStats, prog: Any) -> None:

    rec = cat.get(name)
    if rec.status == "done":  # a duplicate completion: the object is recorded once
        stats.duplicates += 1
        return
    stats.busy_s += float(res.get("task_s") or 0.0)
    stats.unstable_rollouts += int(res.get("unstable_rollouts") or 0)
    if res.get("ok"):
        try:
            rec = cat.mark_done(name, res["grasp_file"])
        except (DatasetError, OSError, ValueError) as exc:
            res = {"ok": False, "error": f"grasp file not usable: {exc}", "worker": res.get("worker")}
        else:
            extra = rec.extra
            if res.get("transfer") is not None:
                extra["transfer"] = res["transfer"]
            elif res.get("reused"):
                tr = _transfer_from_file(cat, rec)
                if tr is not None:
                    extra["transfer"] = tr
            cat.update(name, extra_json=json.dumps(extra, sort_keys=True, default=str), worker=res.get("worker"),
                       **(res.get("views") or {}))
            if res.get("reused"):
                stats.reused += 1
            stats.completed.append({"name": name, "task_s": res.get("task_s"), "grasps": rec.grasps,
                                    "successes": rec.successes, "robust": rec.robust, "evaluations": rec.evaluations,
                                    "augmented": rec.core_object is not None, "reused": bool(res.get("reused"))})
            return
    err = res.get("error") or "unknown error"
    cat.mark_failed(name, err, worker=res.get("worker"))
    stats.failed.append({"name": name, "stage": "search" if rec.core_object is None else "transfer", "error": err})
    prog.log(f"failed: {name}: {err}")


def _backfill(cat: Any) -> None:
    """Done augmentations whose transfer summary did not reach the catalog (a driver killed between
    marking them done and recording it): read it back from the grasp file."""
    for rec in cat.objects(status="done", kind="augmented"):
        extra = rec.extra
        if "transfer" not in extra:
            tr = _transfer_from_file(cat, rec)
            if tr is not None:
                extra["transfer"] = tr
                cat.update(rec.name, extra_json=json.dumps(extra, sort_keys=True, default=str))


def _transfer_from_file(cat: Any, rec: Any) -> dict | None:

    try:
        t = read_run_attrs(cat.absolute(rec.grasp_file)).get("transfer")
        return json.loads(t) if isinstance(t, str) else None
    except Exception:
        return None


def _fail_orphans(cat: Any, stats: RunStats, prog: Any) -> int:
    """Mark failed the pending augmentations whose core object failed; return how many."""
    n = 0
    for rec in cat.objects(status="pending", kind="augmented"):
        if rec.core_object not in cat:
            continue
        core = cat.get(rec.core_object)
        if core.status == "failed":
            err = f"core object {core.name} failed: {core.error}"
            cat.mark_failed(rec.name, err)
            stats.failed.append({"name": rec.name, "stage": "core", "error": err})
            n += 1
    if n:
        prog.log(f"{n} augmentation(s) not run: their core object failed")
    return n
