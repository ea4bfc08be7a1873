"""qdgset.atomic: a write that fails midway leaves the old file as it was and no temporary file."""

from __future__ import annotations

import os

import pytest

from qdgset.atomic import (
    TEMP_SUFFIX,
    atomic_path,
    copy_atomic,
    temp_path,
    write_bytes_atomic,
    write_text_atomic,
)


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_write_replaces_and_leaves_no_temp(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("old")
    assert write_text_atomic(p, "new é") == p
    assert p.read_text(encoding="utf-8") == "new é"
    write_bytes_atomic(p, b"\x00\x01")
    assert p.read_bytes() == b"\x00\x01"
    assert _leftovers(tmp_path) == []


def test_failure_midway_keeps_old_file(tmp_path):
    p = tmp_path / "a.h5"
    p.write_bytes(b"old contents")
    seen = []
    with pytest.raises(RuntimeError, match="midway"):
        with atomic_path(p) as tmp:
            seen.append(tmp)
            with open(tmp, "wb") as fh:
                fh.write(b"half of the new")
            raise RuntimeError("midway")
    assert p.read_bytes() == b"old contents"
    assert not seen[0].exists()
    assert _leftovers(tmp_path) == []


def test_failure_before_anything_written(tmp_path):
    p = tmp_path / "never.txt"
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(p):
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_folder_written_atomically_and_cleaned_on_failure(tmp_path):
    target = tmp_path / "store.zarr"
    with pytest.raises(ValueError):
        with atomic_path(target, fsync=False) as tmp:
            (tmp / "sub").mkdir(parents=True)
            (tmp / "sub" / "x").write_text("1")
            raise ValueError
    assert list(tmp_path.iterdir()) == []
    with atomic_path(target, fsync=False) as tmp:
        tmp.mkdir()
        (tmp / "x").write_text("1")
    assert (target / "x").read_text() == "1"
    assert _leftovers(tmp_path) == []


def test_copy_failing_midway_keeps_old(tmp_path, monkeypatch):
    src = tmp_path / "src.bin"
    src.write_bytes(os.urandom(3 << 20))
    dst = tmp_path / "out" / "dst.bin"
    dst.parent.mkdir()
    dst.write_bytes(b"old")

    import shutil

    real = shutil.copyfileobj

    def broken(fi, fo, length=0):
        fo.write(fi.read(1000))
        raise OSError("disk full")

    monkeypatch.setattr(shutil, "copyfileobj", broken)
    with pytest.raises(OSError, match="disk full"):
        copy_atomic(src, dst)
    assert dst.read_bytes() == b"old"
    assert _leftovers(dst.parent) == []
    monkeypatch.setattr(shutil, "copyfileobj", real)
    copy_atomic(src, tmp_path / "new" / "dst.bin")
    assert (tmp_path / "new" / "dst.bin").read_bytes() == src.read_bytes()


def test_temp_names_are_hidden_unique_and_found_by_the_cleaner(tmp_path):
    from qdgset.dataset.graspfile import remove_stale_temp_files

    p = tmp_path / "x.h5"
    a, b = temp_path(p), temp_path(p, tag=".part")
    assert a != b and a.parent == b.parent == tmp_path
    assert a.name.startswith(".x.h5.") and a.name.endswith(TEMP_SUFFIX)
    assert b.name.endswith(".part" + TEMP_SUFFIX)
    a.write_text("left by a killed writer")
    assert remove_stale_temp_files(tmp_path, older_than_s=0) == [a]
