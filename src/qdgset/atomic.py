"""Atomic file writes: a reader sees the old file or the new one, never a partial one.

Every writer of a result file (grasp files, meshes, exports, caches, the run summary) goes through
here. The data go to a temporary file in the destination's folder (same file system, so the final
``os.replace`` is an atomic rename), which is fsynced, renamed over the destination, and the folder
is fsynced so that the rename itself survives a power cut. A write that fails or is interrupted
removes its temporary file and leaves the old destination untouched; a process killed outright
leaves a hidden ``.<name>.<pid>.<random>.tmp`` that :func:`qdgset.dataset.graspfile.remove_stale_temp_files`
cleans up later.

- :func:`atomic_path`: context manager yielding the temporary path to write (any writer: h5py,
  trimesh, zarr folders);
- :func:`write_bytes_atomic`, :func:`write_text_atomic`, :func:`copy_atomic`: the common cases;
- :func:`temp_path`, :func:`fsync_file`, :func:`fsync_dir`: the pieces, for writers that publish
  differently (``os.link`` in :mod:`qdgset.pipeline.tasks`).

This module imports nothing from qdgset (a bottom-layer helper, docs/api.md "Layers").
"""

from __future__ import annotations

import os
import secrets
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

#: Suffix of every temporary file (``remove_stale_temp_files`` looks for ``.*<TEMP_SUFFIX>``).
TEMP_SUFFIX = ".tmp"


def temp_path(path: str | os.PathLike, *, tag: str = "") -> Path:
    """A fresh hidden temporary name beside ``path``: ``.<name>.<pid>.<8 hex><tag>.tmp``."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{tag}{TEMP_SUFFIX}")


def fsync_file(path: str | os.PathLike) -> None:
    """Flush a closed file's data to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(folder: str | os.PathLike) -> None:
    """Flush a folder's entries (a rename or link in it) to disk; a no-op where not supported."""
    if os.name != "posix":
        return
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _remove(tmp: Path) -> None:
    try:
        if tmp.is_dir() and not tmp.is_symlink():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink()
    except FileNotFoundError:
        pass


@contextmanager
def atomic_path(path: str | os.PathLike, *, fsync: bool = True, tag: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; when the block ends normally, rename it over ``path``.

    The block writes the temporary path (a file, or a folder such as a zarr store) and closes it.
    With ``fsync`` a file is flushed before the rename and the folder after it. If the block raises
    (or the rename fails) the temporary is removed and ``path`` is left as it was.
    """
    path = Path(path)
    tmp = temp_path(path, tag=tag)
    try:
        yield tmp
        if fsync and tmp.is_file():
            fsync_file(tmp)
        os.replace(tmp, path)
    except BaseException:
        _remove(tmp)
        raise
    if fsync:
        fsync_dir(path.parent)


def write_bytes_atomic(path: str | os.PathLike, data: bytes, *, fsync: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically; return the path."""
    path = Path(path)
    with atomic_path(path, fsync=fsync) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
    return path


def write_text_atomic(path: str | os.PathLike, text: str, *, fsync: bool = True) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; return the path."""
    return write_bytes_atomic(path, text.encode("utf-8"), fsync=fsync)


def copy_atomic(src: str | os.PathLike, dst: str | os.PathLike) -> Path:
    """Copy a file so that ``dst`` is either absent/old or complete; creates ``dst``'s folder."""
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(dst) as tmp:
        with open(src, "rb") as fi, open(tmp, "wb") as fo:
            shutil.copyfileobj(fi, fo, 1 << 20)
    return dst
