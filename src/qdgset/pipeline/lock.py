"""One driver per dataset folder: an exclusive ``flock`` on ``.qdgset-generate.lock`` inside it.

:func:`dataset_lock` is what makes a second ``qdgset generate`` on the same ``--out`` fail at once
with a clear message instead of two drivers writing one catalog (docs/catalog.md).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from qdgset.errors import ConfigError

LOCK_NAME = ".qdgset-generate.lock"


@contextmanager
def dataset_lock(root: Path) -> Iterator[None]:
    """An exclusive lock on the dataset folder for this driver (ConfigError when another holds it).

    The lock file is removed when the run ends (a finished dataset leaves nothing behind); after a
    kill it stays, unlocked, and the next run takes it over. A driver that opened the file just
    before another one removed it notices (the path no longer names the file it locked) and
    retries on the new file.
    """
    root.mkdir(parents=True, exist_ok=True)
    path = root / LOCK_NAME
    for _attempt in range(20):
        fh = open(path, "a+")
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no lock
            break
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            other = fh.read().strip()
            fh.close()
            raise ConfigError(
                f"{root}: another 'qdgset generate' is working on this dataset ({other or 'pid unknown'}); "
                "wait for it or use another --out"
            ) from None
        try:
            same = os.stat(path).st_ino == os.fstat(fh.fileno()).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        fh.close()  # removed by the driver that just finished: lock the new file instead
    try:
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()} since {datetime.now(timezone.utc).isoformat(timespec='seconds')}\n")
        fh.flush()
        yield
    finally:
        try:
            os.unlink(path)  # still holding the lock: nobody else can be using this file
        except OSError:
            pass
        fh.close()


class Held:
    """``with Held(cm):`` exits a context manager that was entered already."""

    def __init__(self, cm: Any) -> None:
        self.cm = cm

    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: Any) -> Any:
        return self.cm.__exit__(*exc)
