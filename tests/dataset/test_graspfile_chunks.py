"""The grasp-file reader's direct chunk path (qdgset.dataset.graspfile._read_chunks): every value it
returns is the one HDF5 (h5py's ``Dataset[()]``) gives, whatever the layout, and anything it does not
handle is left to HDF5."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from qdgset.dataset import graspfile as gf
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.graspfile import read_grasp_arrays, read_grasp_file, write_grasp_file

from ._helpers import make_grasps

pytest.importorskip("deflate")

GZ = dict(compression="gzip", shuffle=True)
_rng = np.random.default_rng(0)
#: (name, data, create_dataset options, read directly?): layouts the direct path reads, and some it leaves to HDF5
CASES = [
    ("edge_first_dim", _rng.normal(size=(1550, 4, 4)), dict(chunks=(388, 2, 2), **GZ), True),
    ("edge_every_dim", _rng.normal(size=(1001, 5, 3)), dict(chunks=(300, 2, 2), **GZ), True),
    ("no_shuffle", _rng.normal(size=(5000, 3)), dict(chunks=(777, 3), compression="gzip"), True),
    ("int32", _rng.integers(-9, 9, size=(20000,)).astype(np.int32), dict(chunks=(3000,), **GZ), True),
    ("int8_one_chunk", _rng.integers(0, 3, size=(40000,)).astype(np.int8), dict(**GZ), True),
    ("nan", np.where(np.arange(9000) % 3, np.nan, 0.5), dict(chunks=(1000,), **GZ), True),
    ("big_endian", np.arange(8000, dtype=">f8"), dict(chunks=(1000,), **GZ), True),  # read as >f8, as h5py does
    ("fletcher32", np.arange(8000, dtype="<f8"), dict(chunks=(1000,), fletcher32=True, **GZ), False),
    ("uncompressed", np.arange(8000, dtype="<f8"), dict(chunks=(1000,)), False),
    ("contiguous", np.arange(8000, dtype="<f8"), dict(), False),
    ("small", np.arange(100, dtype="<f8"), dict(**GZ), False),  # below _DIRECT_BYTES: HDF5 is quicker
]


@pytest.mark.parametrize("name,data,opts,direct", CASES, ids=[c[0] for c in CASES])
def test_direct_read_equals_hdf5(tmp_path, monkeypatch, name, data, opts, direct):
    p = tmp_path / f"{name}.h5"
    with h5py.File(p, "w") as f:
        f.create_dataset("x", data=data, **opts)
    with h5py.File(p, "r") as f:
        want = f["x"][()]
    done = []
    real = gf._read_chunks
    monkeypatch.setattr(gf, "_read_chunks", lambda *a: done.append(r := real(*a)) or r)
    fid = gf.open_fid(p)
    try:
        got = gf._read_dataset(fid, "x", lambda: memoryview(p.read_bytes()))
    finally:
        fid.close()
    assert got.dtype == want.dtype and got.shape == want.shape and got.flags.c_contiguous
    assert got.tobytes() == want.tobytes()
    assert any(r is not None for r in done) == direct


def test_unwritten_chunks_are_left_to_hdf5(tmp_path):
    p = tmp_path / "sparse.h5"
    with h5py.File(p, "w") as f:  # only the first of four chunks written: the rest are the fill value
        d = f.create_dataset("x", shape=(8000,), dtype="<f8", chunks=(2000,), compression="gzip", shuffle=True,
                             fillvalue=7.0)
        d[:2000] = np.arange(2000)
    fid = gf.open_fid(p)
    try:
        got = gf._read_dataset(fid, "x", lambda: memoryview(p.read_bytes()))
    finally:
        fid.close()
    np.testing.assert_array_equal(got, np.r_[np.arange(2000), np.full(6000, 7.0)])


def _big_file(tmp_path, n=3000):
    g = make_grasps(n, seed=5)
    return write_grasp_file(tmp_path / "grasps" / "box.h5", g), g


def test_grasp_file_same_with_and_without_the_direct_path(tmp_path, monkeypatch):
    p, g = _big_file(tmp_path)
    direct_file, direct_arrays = read_grasp_file(p), read_grasp_arrays(p)
    image = read_grasp_file(p, image=p.read_bytes())  # merge's way: the bytes it hashed
    monkeypatch.setattr(gf._H5, "inflate", None)  # without libdeflate: HDF5 reads every chunk
    hdf5_file, hdf5_arrays = read_grasp_file(p), read_grasp_arrays(p)
    for a in (direct_file, image):
        for key in ("transforms", "descriptors", "genomes"):
            assert getattr(a, key).tobytes() == getattr(hdf5_file, key).tobytes()
        for k, v in hdf5_file.labels.items():
            assert a.labels[k].dtype == v.dtype and a.labels[k].tobytes() == v.tobytes()
    for key in ("transforms", "descriptors"):
        assert direct_arrays[key].tobytes() == hdf5_arrays[key].tobytes() == getattr(g, key).tobytes()
    assert direct_arrays["mesh_file"] == hdf5_arrays["mesh_file"]


def test_corrupt_chunk_is_a_dataset_error(tmp_path):
    p, _ = _big_file(tmp_path)
    with h5py.File(p, "r") as f:
        info = f["grasps/transforms"].id.get_chunk_info(0)
    raw = bytearray(p.read_bytes())
    raw[info.byte_offset + 8:info.byte_offset + 40] = b"\xff" * 32  # inside the deflate stream
    p.write_bytes(bytes(raw))
    with pytest.raises(DatasetError, match="box.h5"):
        read_grasp_arrays(p)
    with pytest.raises(DatasetError, match="box.h5"):
        read_grasp_file(p)
