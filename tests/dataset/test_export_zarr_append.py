"""The zarr export's appended arrays (qdgset.dataset.export._Appender): rows arriving in pieces of any
size give the same store, byte for byte, as the array written in one piece with the same chunks
(the array grows by doubling and is cut to its rows when closed, docs/scale.md)."""

from __future__ import annotations

import numpy as np
import pytest

from qdgset.dataset.export import _Appender

zarr = pytest.importorskip("zarr")


def _files(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("pieces", [[5, 1, 30, 2, 2, 19], [7, 7, 7], [3], [64, 1], [0, 9, 0, 40]])
def test_appended_array_is_the_array_written_at_once(tmp_path, pieces):
    rng = np.random.default_rng(len(pieces))
    rows = rng.normal(size=(sum(pieces), 4, 4))
    g = zarr.open_group(str(tmp_path / "a.zarr"), mode="w")
    a = _Appender(g, "x", chunk=7)
    start = 0
    for n in pieces:
        a.add(rows[start:start + n])
        start += n
    a.close()
    chunk = 7 if len(rows) >= 7 else len(rows)  # fewer rows than a chunk: one chunk of them all
    ref = zarr.open_group(str(tmp_path / "b.zarr"), mode="w")
    ref.create_array("x", data=rows, chunks=(chunk, 4, 4))
    got = zarr.open_group(str(tmp_path / "a.zarr"), mode="r")["x"]
    assert got.shape == rows.shape
    np.testing.assert_array_equal(got[...], rows)
    assert _files(tmp_path / "a.zarr" / "x") == _files(tmp_path / "b.zarr" / "x")
