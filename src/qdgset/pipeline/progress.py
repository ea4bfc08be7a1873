"""The run's progress display: objects done of total, simulated trials, robust grasps, failures, ETA.

A rich bar on a terminal, a plain line on stderr at least every 10 s elsewhere
(:class:`qdgset.progress.Progress`). Workers report the trials and robust grasps of the object they
are searching through a small file beside its future grasp file (:func:`write_task_progress`), so
the driver's line moves during a long search too, on local workers and on a cluster alike.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from qdgset.atomic import write_text_atomic
from qdgset.progress import Progress

#: Suffix of the per-task progress files (a temporary-file suffix: a dead run's are cleaned up).
PROGRESS_SUFFIX = ".progress.tmp"


def task_progress_path(grasps_dir: Path, name: str) -> Path:
    return Path(grasps_dir) / f".{name}{PROGRESS_SUFFIX}"


def write_task_progress(path: Path, **values: Any) -> None:
    """Atomically replace the progress file of a running task (never raises; not fsynced: a display)."""
    try:
        write_text_atomic(path, json.dumps(values), fsync=False)
    except OSError:
        pass


def read_task_progress(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


class RunProgress:
    """A context manager; ``update(done=, total=, trials=, robust=, failed=, running=, stage=)``.

    ``enabled=False`` shows no progress; messages still go to stderr through :meth:`log` unless
    ``quiet``. ``tty`` forces the bar or the plain lines (default: the bar on a terminal).
    """

    def __init__(self, enabled: bool = True, *, description: str = "qdgset generate", quiet: bool = False,
                 tty: bool | None = None, interval: float | None = None, stream: Any = None) -> None:
        kw: dict[str, Any] = {}
        if interval is not None:
            kw["interval"] = interval
        self._p = Progress(description, enabled=enabled, quiet=quiet, tty=tty, stream=stream, **kw)

    def __enter__(self) -> "RunProgress":
        self._p.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._p.__exit__(*exc)

    def update(self, *, done: int, total: int, grasps: int | None = None, robust: int = 0, failed: int = 0,
               running: int = 0, stage: str | None = None, trials: int | None = None, eta_s: float | None = None) -> None:
        fields: dict[str, Any] = {"trials": int(trials or 0), "robust": int(robust)}
        fields["failed"] = int(failed)
        fields["running"] = int(running)
        self._p.update(completed=done, total=total, stage=stage, eta_s=eta_s, **fields)

    def log(self, message: str) -> None:
        self._p.log(message)

    def line(self) -> str:
        return self._p.line()
