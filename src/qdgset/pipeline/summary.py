"""What a ``qdgset generate`` run leaves beside its dataset: ``run_summary.json`` and the report.

:class:`RunStats` counts what the driver saw this run; :func:`run_summary` turns it and the
catalog into the summary (its keys: docs/catalog.md); :func:`write_summary` writes it atomically;
:func:`build_report_if_available` builds the HTML report where the report layer is installed (a
broken report never fails the run).
"""

from __future__ import annotations

import json
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from qdgset.atomic import write_text_atomic
from qdgset.pipeline.config import GenerateConfig

SUMMARY_NAME = "run_summary.json"


def utc_now() -> str:
    """Current UTC time, ISO 8601 to the second."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


class RunStats:
    """What the driver saw this run: objects completed and failed, duplicates, resubmissions."""

    def __init__(self) -> None:
        self.completed: list[dict] = []
        self.failed: list[dict] = []
        self.duplicates = 0
        self.resubmitted = 0
        self.reused = 0
        self.busy_s = 0.0
        self.unstable_rollouts = 0  # trials whose simulation went unstable (counted as failed)


def run_summary(cfg: GenerateConfig, ds: Any, stats: RunStats, executor: dict, started: str, t_start: float,
                reclaimed: int, entries: int) -> dict:
    """The run summary: settings, executor, this run's counts and rates, the dataset's totals, transfers, failures."""
    cat = ds.catalog
    wall = time.time() - t_start
    done = cat.objects(status="done")
    core_done = [r for r in done if r.core_object is None]
    aug_done = [r for r in done if r.core_object is not None]
    ran = [c for c in stats.completed if not c["reused"]]
    busy = sum(float(c.get("task_s") or 0.0) for c in ran)
    robust_run = sum(int(c.get("robust") or 0) for c in ran)
    transfers = [r.extra.get("transfer") for r in aug_done if r.extra.get("transfer")]
    workers = executor.get("workers") or 1

    def tot(rows: list, col: str) -> int:
        return int(sum(getattr(r, col) or 0 for r in rows))

    return {
        "format": "qdgset-run-summary/1",
        "started_at": started,
        "finished_at": utc_now(),
        "wall_s": round(wall, 3),
        "config": cfg.path or ("built-in default job" if cfg.is_default else None),
        "settings": cfg.result_settings(),
        "settings_hash": cfg.settings_hash(),
        "executor": executor,
        "source_objects": entries,
        "catalog": cat.count_by_status(),
        "this_run": {
            "objects_finished": len(stats.completed),
            "objects_searched": len(ran),
            "objects_reused": stats.reused,
            "objects_failed": len(stats.failed),
            "reclaimed_running": reclaimed,
            "resubmitted_lost_tasks": stats.resubmitted,
            "duplicate_completions_ignored": stats.duplicates,
            "worker_busy_s": round(busy, 3),
            "objects_per_hour": round(len(ran) / wall * 3600.0, 2) if wall > 0 and ran else 0.0,
            "robust_grasps": robust_run,
            "robust_per_core_hour": round(robust_run / (wall * workers) * 3600.0, 1) if wall > 0 else 0.0,
            "robust_per_busy_hour": round(robust_run / busy * 3600.0, 1) if busy > 0 else 0.0,
            "unstable_rollouts": stats.unstable_rollouts,
        },
        "dataset": {
            "core_done": len(core_done),
            "augmented_done": len(aug_done),
            "grasps": tot(done, "grasps"),
            "successes": tot(done, "successes"),
            "robust": tot(done, "robust"),
            "evaluations": tot(done, "evaluations"),
            "robust_core": tot(core_done, "robust"),
            "robust_augmented": tot(aug_done, "robust"),
            "evaluations_core": tot(core_done, "evaluations"),
            "evaluations_augmented": tot(aug_done, "evaluations"),
        },
        "transfer": {
            "augmented": len(transfers),
            "threshold": cfg.threshold,
            "threshold_rule": "configured" if cfg.transfer_threshold is not None else
                              f"auto: 500 x budget / 5000 (budget {cfg.budget})",
            "successful": sum(1 for t in transfers if t.get("success")),
            "mean_rate": round(sum(t.get("rate", 0.0) for t in transfers) / len(transfers), 4) if transfers else None,
        },
        "failures": [{"name": r.name, "error": r.error} for r in cat.objects(status="failed")][:50],
    }


def write_summary(path: Path, data: dict) -> None:
    """Write a run summary (JSON) atomically."""
    write_text_atomic(path, json.dumps(data, indent=2, sort_keys=False, default=str) + "\n")


def build_report_if_available(root: Path, quiet: bool) -> dict:
    """``qdgset.report.build_report(dataset_dir, out_dir)`` where the report layer offers it."""
    import importlib
    import importlib.util

    def say(msg: str) -> None:
        if not quiet:
            print(msg, flush=True)

    if importlib.util.find_spec("qdgset.report") is None:
        say("report skipped: qdgset.report is not installed")
        return {"built": False, "reason": "qdgset.report not installed"}
    try:
        mod = importlib.import_module("qdgset.report")
    except Exception as exc:  # noqa: BLE001 - a broken report layer must not fail the run
        say(f"report skipped: qdgset.report cannot be imported ({type(exc).__name__}: {exc})")
        return {"built": False, "reason": f"import failed: {exc}"}
    build = getattr(mod, "build_report", None)
    if build is None:
        say("report skipped: qdgset.report has no build_report(dataset_dir, out_dir) yet")
        return {"built": False, "reason": "qdgset.report has no build_report"}
    out_dir = root / "report"
    try:
        result = build(root, out_dir)
    except Exception as exc:  # noqa: BLE001
        say(f"report failed: {type(exc).__name__}: {exc}")
        return {"built": False, "reason": f"build_report failed: {exc}"}
    say(f"report: {out_dir}")
    return {"built": True, "dir": str(out_dir), "result": str(result) if result is not None else None}
