"""Output locations checked before any work: a command that would fail to write its result says so
at once, in one line naming the argument and the path, instead of after minutes of simulation.

:func:`check_output_file` (a file to be written: its folder is created where missing and must take a
new file) and :func:`check_output_dir` (a folder to be created or reused) raise
:class:`qdgset.errors.ConfigError`. The check writes and removes a small probe file, which is the
only test that holds on every file system (permission bits say nothing on ``/proc``, read-only
mounts or network shares).
"""

from __future__ import annotations

import errno
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

from qdgset.errors import ConfigError


def _why(exc: OSError) -> str:
    return exc.strerror or errno.errorcode.get(exc.errno or 0, type(exc).__name__)


def _first_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _ensure_folder(folder: Path, arg: str, target: Path) -> None:
    """Create ``folder`` (and its parents) unless it exists; ConfigError naming ``arg`` otherwise."""
    base = _first_existing(folder)
    if base.exists() and not base.is_dir():
        raise ConfigError(f"{arg} {target}: {base} is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{arg} {target}: cannot create the folder {folder} ({_why(exc)})") from None
    if not folder.is_dir():
        raise ConfigError(f"{arg} {target}: {folder} is not a folder")


def _probe(folder: Path, arg: str, target: Path) -> None:
    """Create and delete a file in ``folder``; ConfigError when that is not possible."""
    try:
        fd, name = tempfile.mkstemp(dir=folder, prefix=".qdgset-write-test-")
    except OSError as exc:
        raise ConfigError(f"{arg} {target}: cannot write in {folder} ({_why(exc)})") from None
    os.close(fd)
    try:
        os.unlink(name)
    except OSError:
        pass


def check_output_file(
    path: str | os.PathLike, *, arg: str = "--out", suffixes: Sequence[str] | None = None, what: str = "file"
) -> Path:
    """Check that ``path`` can be written as a new or replaced file; return it.

    ``suffixes`` (e.g. ``(".h5", ".hdf5")``) are the accepted file name endings. The folder is
    created where missing; an existing folder at ``path`` itself, a file where a folder should be,
    and an unwritable folder are refused.
    """
    p = Path(os.path.expanduser(os.fspath(path)))
    if suffixes and p.suffix.lower() not in tuple(s.lower() for s in suffixes):
        raise ConfigError(f"{arg} {p}: expected a {' or '.join(suffixes)} {what} name")
    if p.is_dir():
        raise ConfigError(f"{arg} {p}: is a folder; give a {what} name")
    folder = p.parent if str(p.parent) else Path(".")
    _ensure_folder(folder, arg, p)
    if p.exists() and not os.access(p, os.W_OK):
        raise ConfigError(f"{arg} {p}: the existing file cannot be replaced (no write permission)")
    _probe(folder, arg, p)
    return p


def check_output_dir(path: str | os.PathLike, *, arg: str = "--out", create: bool = True) -> Path:
    """Check that ``path`` is (or can be created as) a writable folder; return it.

    With ``create`` the folder is made (parents included); otherwise only its nearest existing
    ancestor is checked, so nothing is left behind.
    """
    p = Path(os.path.expanduser(os.fspath(path)))
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{arg} {p}: exists and is not a folder")
    if create:
        _ensure_folder(p, arg, p)
        _probe(p, arg, p)
        return p
    base = _first_existing(p)
    if not base.is_dir():
        raise ConfigError(f"{arg} {p}: {base} is a file, not a folder")
    _probe(base, arg, p)
    return p
