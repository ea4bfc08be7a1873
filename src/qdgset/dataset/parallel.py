"""Per-object work in a process pool, results in input order (subset, merge, export, import-acronym).

:func:`ordered_map` runs ``fn(item)`` for every item and yields the results in the items' order,
with at most ``window`` items in flight: memory stays bounded by a few objects whatever the size of
the dataset, and the caller (the only writer of the output catalog) sees the same sequence of
results whatever the worker count, so outputs are bit-identical with 1 or N workers.

Workers are started by the ``forkserver`` method where the platform has it (a fresh interpreter
that forks workers; never a fork of a process that holds open HDF5 or SQLite handles or a progress
thread), else ``spawn``. They ignore Ctrl-C and take SIGTERM's default action, so an interrupted
command's main process stops them and cleans up its partial output (docs/scale.md).

:func:`resolve_workers` turns a ``--workers`` value into a count: ``None`` is one per CPU this process
may use, but small jobs (fewer than :data:`MIN_ITEMS_PER_WORKER` items per worker) run in-process,
where starting interpreters would cost more than it saves.
"""

from __future__ import annotations

import os
import signal
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

from qdgset.dataset.errors import DatasetError

T = TypeVar("T")
R = TypeVar("R")

#: With ``--workers`` left at its default, a pool starts only with at least this many items per worker.
MIN_ITEMS_PER_WORKER = 32


def cpu_count() -> int:
    """CPUs this process may run on (its affinity mask where the platform has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def resolve_workers(workers: int | None, items: int) -> int:
    """Worker processes for ``items`` pieces of work: ``workers`` as given (at most one per item),
    or by default one per CPU for jobs big enough to gain from it (see the module docstring)."""
    if workers is not None:
        if int(workers) < 1:
            raise DatasetError(f"--workers must be at least 1, got {workers}")
        return max(1, min(int(workers), max(1, items)))
    n = cpu_count()
    return n if items >= n * MIN_ITEMS_PER_WORKER else 1


def _quiet_worker() -> None:
    """Worker start-up: Ctrl-C goes to the main process only, SIGTERM ends the worker at once."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _context() -> Any:
    import multiprocessing as mp

    method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
    return mp.get_context(method)


def ordered_map(fn: Callable[[T], R], items: Iterable[T], workers: int, *, window: int | None = None) -> Iterator[R]:
    """``fn(item)`` for each item, yielded in order; in ``workers`` processes when more than one.

    ``fn`` and the items must be picklable (module-level functions, plain data). At most ``window``
    items (default 2 per worker) are in flight. An exception raised by ``fn`` is raised here, at
    that item's turn; closing the generator early (an error, Ctrl-C, SIGTERM) stops the workers.
    """
    if workers <= 1:
        for item in items:
            yield fn(item)
        return
    from concurrent.futures import ProcessPoolExecutor

    window = max(1, window or 2 * workers)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=_context(), initializer=_quiet_worker)
    pending: deque = deque()
    it = iter(items)
    ok = False
    try:
        for item in it:
            pending.append(pool.submit(fn, item))
            if len(pending) >= window:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
        ok = True
    finally:
        if ok:
            pool.shutdown(wait=True)
        else:
            _stop(pool, pending)


def _stop(pool: Any, pending: deque) -> None:
    """Stop a pool now: cancel what has not started, kill the workers (their work is discarded)."""
    for f in pending:
        f.cancel()
    procs = list(getattr(pool, "_processes", {}).values())  # the executor has no public terminate
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        try:
            p.terminate()
        except (OSError, ValueError):
            pass
    for p in procs:
        try:
            p.join(5)
        except (OSError, ValueError, AssertionError):
            pass
