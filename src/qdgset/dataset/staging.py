"""Whole-folder outputs that appear complete or not at all (subset, merge, every export).

:func:`staged_folder` builds an output in a hidden sibling ``.<OUT>.partial-<pid>-<hex>`` and renames
it to ``OUT`` only when the work is done. While it runs, the partial folder holds a ``.lock`` file
locked by the writing process (``fcntl.flock``; the kernel drops the lock when the process dies,
even by SIGKILL). The next run that writes ``OUT`` finds partial folders whose lock is free — left
by a killed run — and removes them (:func:`sweep_partials`); one whose lock is held belongs to a
run still going and is left alone. An error, Ctrl-C or SIGTERM (the CLI turns it into an
interrupt) removes the partial folder at once. Nothing under ``OUT`` ever looks complete before
it is.

Files inside the partial folder are written without a flush each (an fsync of file and folder costs
~10 ms per file here, most of an export's time); the whole folder is flushed once (``os.sync``)
before the rename, and the rename itself is flushed, so a power cut after the rename finds every
file complete.

:func:`remove_dead_temp_files` does the same for the temporary files of :mod:`qdgset.atomic`
(``.<name>.<pid>.<hex>.tmp``) inside a dataset that is extended in place (``import-acronym``).
"""

from __future__ import annotations

import os
import secrets
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from qdgset.atomic import TEMP_SUFFIX, fsync_dir
from qdgset.dataset.errors import DatasetError

LOCK_NAME = ".lock"
PARTIAL_TAG = ".partial-"


def check_new_folder(out: str | os.PathLike) -> Path:
    """An output folder must be absent or empty."""
    out = Path(out)
    if out.exists():
        if not out.is_dir():
            raise DatasetError(f"{out}: exists and is not a folder")
        if any(out.iterdir()):
            raise DatasetError(f"{out}: output folder is not empty (choose a new one)")
    return out


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


def _lock(path: Path) -> int | None:
    """An open, exclusively locked file descriptor of ``path``, or None when another process holds it."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        import fcntl
    except ImportError:  # no flock on this platform: the lock file's pid says who writes
        os.write(fd, str(os.getpid()).encode())
        return fd
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    os.ftruncate(fd, 0)
    os.write(fd, str(os.getpid()).encode())
    return fd


def _owner_gone(partial: Path) -> bool:
    """True where the run that wrote ``partial`` is no longer running."""
    lock = partial / LOCK_NAME
    if not lock.exists():  # a partial folder of a version without the lock: judge by its pid
        try:
            pid = int(partial.name.split(PARTIAL_TAG, 1)[1].split("-", 1)[0])
        except (IndexError, ValueError):
            return True
        return not _pid_alive(pid)
    try:
        import fcntl  # noqa: F401
    except ImportError:
        try:
            return not _pid_alive(int(lock.read_text() or "0"))
        except (OSError, ValueError):
            return True
    fd = _lock(lock)
    if fd is None:
        return False
    os.close(fd)
    return True


def sweep_partials(out: str | os.PathLike) -> list[Path]:
    """Remove the partial folders of ``out`` left by killed runs; return what was removed."""
    out = Path(out).absolute()
    removed = []
    if not out.parent.is_dir():
        return removed
    for p in sorted(out.parent.glob(f".{out.name}{PARTIAL_TAG}*")):
        if p.is_dir() and _owner_gone(p):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


@contextmanager
def staged_folder(out: str | os.PathLike) -> Iterator[Path]:
    """Yield a hidden, locked partial folder beside ``out``; rename it to ``out`` when the block ends
    normally, remove it when the block raises (or is interrupted). ``out`` must be absent or empty."""
    out = check_new_folder(out).absolute()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}{PARTIAL_TAG}{os.getpid()}-{secrets.token_hex(3)}")
    tmp.mkdir()
    fd = _lock(tmp / LOCK_NAME)
    try:
        yield tmp
        check_new_folder(out)
        (tmp / LOCK_NAME).unlink()
        if hasattr(os, "sync"):
            os.sync()  # every file of the output on disk before it gets its name
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
        fsync_dir(out.parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if fd is not None:
            os.close(fd)


def remove_dead_temp_files(folder: str | os.PathLike) -> list[Path]:
    """Delete the temporary files (:mod:`qdgset.atomic`) in ``folder`` whose writing process is gone."""
    removed = []
    folder = Path(folder)
    if not folder.is_dir():
        return removed
    for p in folder.glob(f".*{TEMP_SUFFIX}"):
        parts = p.name[1:].split(".")
        pid = next((int(x) for x in reversed(parts[:-2]) if x.isdigit()), None)
        if pid is None or pid == os.getpid() or _pid_alive(pid):
            continue
        try:
            if p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink()
            removed.append(p)
        except FileNotFoundError:
            pass
    return removed
