"""The run's progress display (rich): objects done of total, grasps, robust grasps, failures, ETA."""

from __future__ import annotations

import sys
from typing import Any


class RunProgress:
    """A context manager; ``update(done=, total=, grasps=, robust=, failed=, running=)``.

    ``enabled=False`` (``--quiet``) shows nothing; messages still go to stderr through :meth:`log`.
    """

    def __init__(self, enabled: bool = True, *, description: str = "generate", quiet: bool = False) -> None:
        self.enabled = enabled and not quiet
        self.quiet = quiet
        self.description = description
        self._progress = None
        self._task = None
        self._console = None

    def __enter__(self) -> "RunProgress":
        if self.enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._console = Console(stderr=True)
            self._progress = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(bar_width=10),
                MofNCompleteColumn(),
                TextColumn("· {task.fields[grasps]:,} grasps · {task.fields[robust]:,} robust · "
                           "[red]{task.fields[failed]} failed[/] ·"),
                TimeElapsedColumn(),
                TextColumn("· ETA"),
                TimeRemainingColumn(compact=True),
                console=self._console,
                transient=False,
            )
            self._progress.__enter__()
            self._task = self._progress.add_task(self.description, total=None, grasps=0, robust=0, failed=0, running=0)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)
            self._progress = None

    def update(self, *, done: int, total: int, grasps: int = 0, robust: int = 0, failed: int = 0, running: int = 0, stage: str | None = None) -> None:
        if self._progress is None:
            return
        kw = {}
        if stage:
            kw["description"] = stage
        self._progress.update(self._task, completed=done, total=total, grasps=grasps, robust=robust, failed=failed, running=running, **kw)

    def log(self, message: str) -> None:
        if self.quiet:
            return
        if self._progress is not None:
            self._progress.console.print(message, highlight=False, markup=False)
        else:
            print(message, file=sys.stderr, flush=True)
