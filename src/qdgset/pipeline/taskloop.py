"""The driver's one scheduling loop: keep an executor full, collect results, resubmit lost tasks.

Both stages of ``qdgset generate`` (preparing meshes, then searching objects) run through
:class:`TaskLoop`. The driver is the only process that writes the catalog, so the loop runs in the
driver and hands every result to a callback there. One round:

1. ``fill()`` submits tasks while :meth:`TaskLoop.has_room` (the executor's capacity);
2. with nothing in flight, ``on_empty()`` may find more work (True: go round again), else the loop
   ends;
3. ``before_wait()`` (a time-limit watchdog, for instance), then the executor's
   :meth:`~qdgset.pipeline.executors.Executor.wait` for the first finished tasks (at most
   :data:`POLL_S`); none finished: ``on_idle()`` and round again;
4. each finished task's result, in submission order, goes to ``on_result(task, result)``; a task
   that raised goes to ``on_error(task, exc)``, which returns the result to record or None when
   the worker was lost;
5. lost tasks: ``ex.recover(...)``, then each is resubmitted (``on_resubmit(task, exc)`` is told)
   while it has attempts left (:attr:`Executor.max_attempts`), else recorded with
   ``on_result(task, give_up(task, exc))``; then ``after_round()``.

Resubmitting is safe because task outputs are deterministic and published first-writer-wins
(:mod:`qdgset.pipeline.tasks`).
"""

from __future__ import annotations

import secrets
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

#: Longest wait for a finished task before the loop's idle work (progress, watchdog) runs.
POLL_S = 0.05


@dataclass
class Task:
    """One task in flight: the name it is known by, its argument and which attempt this is."""

    name: str
    arg: Any
    attempt: int = 1
    #: When the driver first saw it running (``time.monotonic()``); set by a watchdog.
    started: float | None = None


class TaskLoop:
    """Tasks ``fn(arg)`` on executor ``ex``; ``key(name, attempt)`` names each submission for the
    executor (a random suffix is added, as Dask keys must not repeat)."""

    def __init__(self, ex: Any, fn: Callable[[Any], Any], key: Callable[[str, int], str]) -> None:
        self.ex = ex
        self.fn = fn
        self.key = key
        self.inflight: dict[Any, Task] = {}

    def has_room(self) -> bool:
        return len(self.inflight) < self.ex.capacity

    def submit(self, name: str, arg: Any, attempt: int = 1) -> Task:
        task = Task(name, arg, attempt)
        fut = self.ex.submit(self.fn, arg, key=f"{self.key(name, attempt)}-{secrets.token_hex(3)}")
        self.inflight[fut] = task
        return task

    def run(
        self,
        *,
        fill: Callable[[], Any],
        on_result: Callable[[Task, dict], Any],
        on_error: Callable[[Task, BaseException], dict | None],
        give_up: Callable[[Task, BaseException], dict],
        on_resubmit: Callable[[Task, BaseException], Any] = lambda task, exc: None,
        on_empty: Callable[[], bool] = lambda: False,
        before_wait: Callable[[], Any] = lambda: None,
        on_idle: Callable[[], Any] = lambda: None,
        after_round: Callable[[], Any] = lambda: None,
    ) -> None:
        """Run until nothing is in flight and neither ``fill`` nor ``on_empty`` adds work (see the
        module docstring for the order of the callbacks)."""
        while True:
            fill()
            if not self.inflight:
                if on_empty():
                    continue
                return
            before_wait()
            finished = self.ex.wait(list(self.inflight), POLL_S)
            if not finished:
                on_idle()
                continue
            lost: list[tuple[Any, Task, BaseException]] = []
            for fut in finished:
                task = self.inflight.pop(fut)
                try:
                    res = fut.result()
                except BaseException as exc:  # noqa: BLE001 - a task failure, handed to on_error
                    res = on_error(task, exc)
                    if res is None:
                        lost.append((fut, task, exc))
                        continue
                on_result(task, res)
            if lost:
                self.ex.recover([f for f, _, _ in lost])
                for _f, task, exc in lost:
                    if task.attempt < self.ex.max_attempts:
                        on_resubmit(task, exc)
                        self.submit(task.name, task.arg, task.attempt + 1)
                    else:
                        on_result(task, give_up(task, exc))
                # tasks still in flight on a broken local pool come back as lost too: next round
            after_round()

