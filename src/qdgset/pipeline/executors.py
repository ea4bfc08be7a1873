"""Where tasks run: in-process, local worker processes (the default) or a Dask cluster.

Every executor takes ``submit(fn, arg, key)`` and returns a future with ``done()``/``result()``,
and ``wait(futures, timeout)`` returns the finished ones; the driver's one loop over them
(:mod:`qdgset.pipeline.taskloop`) runs in the driver, so it is the only process that writes the
catalog. A task lost with its
worker comes back as an exception that :meth:`Executor.is_lost` recognises; the driver then
resubmits it (up to a few attempts), which is safe because a task's output name and content are
deterministic and publishing is first-writer-wins (:mod:`qdgset.pipeline.tasks`).

- :class:`InlineExecutor` (``--workers 0``): runs each task in the driver (debugging, tests).
- :class:`LocalExecutor` (``--workers N``, default one per CPU): a ``ProcessPoolExecutor`` with the *spawn*
  start method (no fork of a process holding SQLite connections or MuJoCo state); a worker that
  dies (segfault, OOM kill) breaks the pool: it is rebuilt and the tasks in flight resubmitted.
  On Linux workers die with the driver (``PR_SET_PDEATHSIG``).
- :class:`DaskExecutor` (``--scheduler tcp://HOST:PORT``): a ``distributed.Client``; tasks of a
  worker that dies are rescheduled by the scheduler on the others (``distributed.scheduler.
  allowed-failures``), and a task it gives up on (``KilledWorker``) is resubmitted by the driver.
  Needs the ``cluster`` extra (``pip install 'qdgset[cluster]'``); imported only when asked for.

Workers read and write the dataset folder, so on a cluster it must be on a file system that every
worker and the driver see under the same path (see ``src/qdgset/pipeline/README.md``).
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import sys
import time
from typing import Any, Callable

from qdgset.errors import ConfigError

_THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _init_local_worker(driver_pid: int | None = None) -> None:
    """Initializer of local worker processes: one BLAS thread; die with the driver (Linux)."""
    for k in _THREAD_ENV:
        os.environ.setdefault(k, "1")
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            import signal

            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
            if driver_pid is not None and os.getppid() != driver_pid:  # the driver died before the call
                os._exit(1)
        except (OSError, AttributeError):
            pass


def _wait_cf(futures: list, timeout: float) -> list:
    """``Executor.wait`` for ``concurrent.futures`` futures: block until the first is done."""
    cf.wait(futures, timeout=timeout, return_when=cf.FIRST_COMPLETED)
    return [f for f in futures if f.done()]


class Executor:
    """Base class (see the module docstring)."""

    name = "executor"
    max_attempts = 3

    def submit(self, fn: Callable[[Any], Any], arg: Any, key: str) -> Any:
        raise NotImplementedError

    @property
    def capacity(self) -> int:
        """How many tasks to keep in flight."""
        return 1

    def wait(self, futures: list, timeout: float) -> list:
        """The futures of ``futures`` that are done, in their order, after waiting at most
        ``timeout`` seconds for the first one (an empty list when none finished). This default
        polls: it sleeps ``timeout`` when none is done yet."""
        finished = [f for f in futures if f.done()]
        if not finished:
            time.sleep(timeout)
        return finished

    def is_lost(self, exc: BaseException) -> bool:
        """True when ``exc`` means the task's worker was lost (resubmit) rather than the task failed."""
        return False

    def recover(self, futures: list | None = None) -> None:
        """Called with the futures of lost tasks, before they are resubmitted."""

    def kill(self, futures: list) -> bool:
        """Stop the tasks of ``futures`` that are stuck (past their time limit). Their futures then
        end as lost tasks; so may others sharing their workers (they are resubmitted). False when
        this executor cannot stop a running task."""
        return False

    def describe(self) -> dict:
        return {"executor": self.name}

    def close(self) -> None:
        pass

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class InlineExecutor(Executor):
    """Runs each task at submission, in the driver process."""

    name = "inline"

    def submit(self, fn, arg, key):
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(arg))
        except BaseException as exc:  # noqa: BLE001 - handed to the driver like any task failure
            fut.set_exception(exc)
        return fut

    def wait(self, futures: list, timeout: float) -> list:
        return _wait_cf(futures, timeout)

    def describe(self) -> dict:
        return {"executor": self.name, "workers": 0}


class LocalExecutor(Executor):
    """``workers`` local processes (spawn start method)."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        if workers < 1:
            raise ConfigError(f"--workers must be >= 1 for local processes (0 runs in-process), got {workers}")
        self.workers = int(workers)
        self._pool: cf.ProcessPoolExecutor | None = None
        self._generation = 0
        self.restarts = 0

    def _ensure(self) -> cf.ProcessPoolExecutor:
        if self._pool is None:
            import multiprocessing as mp

            self._pool = cf.ProcessPoolExecutor(
                max_workers=self.workers, mp_context=mp.get_context("spawn"), initializer=_init_local_worker,
                initargs=(os.getpid(),),
            )
        return self._pool

    def submit(self, fn, arg, key):
        try:
            fut = self._ensure().submit(fn, arg)
        except cf.process.BrokenProcessPool:
            self._restart()
            fut = self._ensure().submit(fn, arg)
        fut.qdgset_pool = self._generation
        return fut

    @property
    def capacity(self) -> int:
        return self.workers + 1

    def wait(self, futures: list, timeout: float) -> list:
        return _wait_cf(futures, timeout)

    def is_lost(self, exc: BaseException) -> bool:
        return isinstance(exc, cf.process.BrokenProcessPool)

    def recover(self, futures: list | None = None) -> None:
        """Rebuild the pool if it is the one that broke (futures of an older pool are ignored)."""
        gens = {getattr(f, "qdgset_pool", None) for f in futures} if futures else {self._generation}
        if self._generation in gens:
            self._restart()

    def kill(self, futures: list) -> bool:
        """Kill the pool's worker processes (a process pool cannot stop one task): the stuck task and
        the others in flight end as lost; the driver resubmits the others."""
        pool = self._pool
        if pool is None:
            return False
        for proc in list(getattr(pool, "_processes", {}).values()):
            try:
                proc.kill()
            except Exception:  # noqa: BLE001 - already gone
                pass
        return True

    def _restart(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
        self._generation += 1
        self.restarts += 1

    def describe(self) -> dict:
        return {"executor": self.name, "workers": self.workers, "pool_restarts": self.restarts}

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskExecutor(Executor):
    """Tasks on a running Dask distributed scheduler at ``address`` (``tcp://HOST:PORT``)."""

    name = "dask"

    def __init__(self, address: str, *, timeout_s: float = 20.0) -> None:
        try:
            import distributed
        except ImportError as exc:
            raise ConfigError(
                f"--scheduler needs Dask distributed, which is not installed ({exc}); "
                "install the cluster extra: pip install 'qdgset[cluster]'"
            ) from exc
        if "://" not in address:
            address = f"tcp://{address}"
        self.address = address
        self._distributed = distributed
        try:
            self.client = distributed.Client(address, timeout=f"{timeout_s}s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"cannot connect to the Dask scheduler at {address} ({type(exc).__name__}: {exc})") from exc
        lost: list[type] = [distributed.KilledWorker]
        try:
            from distributed.comm.core import CommClosedError

            lost.append(CommClosedError)
        except ImportError:  # pragma: no cover
            pass
        lost.append(cf.CancelledError)
        try:
            import asyncio

            lost.append(asyncio.CancelledError)
        except ImportError:  # pragma: no cover
            pass
        self._lost = tuple(lost)
        self._capacity = (0.0, 2)

    def submit(self, fn, arg, key):
        return self.client.submit(fn, arg, key=key, pure=False, retries=0)

    @property
    def capacity(self) -> int:
        t, cap = self._capacity
        if time.monotonic() - t > 2.0:
            try:
                threads = sum(self.client.nthreads().values())
            except Exception:  # scheduler briefly unreachable: keep going with a small window
                threads = 1
            cap = max(2, 2 * threads)
            self._capacity = (time.monotonic(), cap)
        return cap

    def is_lost(self, exc: BaseException) -> bool:
        return isinstance(exc, self._lost)

    def kill(self, futures: list) -> bool:
        """Cancel the tasks (Dask cannot interrupt a running task's thread: the task's own time
        check stops it at its next search generation)."""
        try:
            self.client.cancel(futures)
        except Exception:  # noqa: BLE001
            return False
        return True

    def describe(self) -> dict:
        try:
            workers = len(self.client.scheduler_info().get("workers", {}))
        except Exception:
            workers = None
        return {"executor": self.name, "scheduler": self.address, "workers": workers}

    def close(self) -> None:
        try:
            self.client.close()
        except Exception:
            pass


def default_workers() -> int:
    """Local worker processes when ``--workers`` is not given: one per CPU this process may use."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    return max(1, n)


def make_executor(workers: int | None = None, scheduler: str | None = None) -> Executor:
    """``scheduler`` → Dask; else ``workers`` local processes (0: in-process; None: one per CPU)."""
    if scheduler:
        return DaskExecutor(scheduler)
    w = default_workers() if workers is None else int(workers)
    if w < 0:
        raise ConfigError(f"--workers must be >= 0, got {w}")
    return InlineExecutor() if w == 0 else LocalExecutor(w)
