"""A task wrapper that kills its worker process the first time it sees a given object (for tests)."""

from __future__ import annotations

import os
from pathlib import Path


def crash_once(arg):
    task, marker_dir, victim = arg
    marker = Path(marker_dir) / f"{task.name}.crashed"
    if task.name == victim and not marker.exists():
        marker.touch()
        os._exit(17)  # the worker process dies mid-task, as with a segfault or an OOM kill
    from qdgset.pipeline.tasks import run_object

    return run_object(task)
