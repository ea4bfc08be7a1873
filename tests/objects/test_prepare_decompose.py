"""Object preparation for simulation: hull vs CoACD, the on-disk cache, mass properties, bad meshes."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from qdgset.errors import MeshError
from qdgset.objects import decompose
from qdgset.objects.prepare import DEFAULT_DENSITY, prepare_object


def l_shape() -> trimesh.Trimesh:
    a = trimesh.creation.box(extents=[0.08, 0.02, 0.02])
    b = trimesh.creation.box(extents=[0.02, 0.08, 0.02])
    b.apply_translation([-0.03, 0.03, 0.0])
    return trimesh.boolean.union([a, b], engine="manifold")


def test_convex_object_uses_its_hull(tmp_path):
    obj = prepare_object(trimesh.creation.box(extents=[0.05, 0.05, 0.05]), cache_dir=tmp_path)
    assert obj.decomposition == "hull" and len(obj.parts) == 1
    assert not list(tmp_path.iterdir())  # nothing cached for hulls
    # default density, friction 1.0, inertia of a solid cube
    assert np.isclose(obj.mass, DEFAULT_DENSITY * 0.05**3)
    assert obj.friction == 1.0
    np.testing.assert_allclose(np.diag(obj.inertia), obj.mass * (2 * 0.05**2) / 12, rtol=1e-6)


def test_given_mass_wins_over_density():
    obj = prepare_object(trimesh.creation.box(extents=[0.1, 0.1, 0.1]), mass=0.3, density=5000)
    assert obj.mass == 0.3 and np.isclose(obj.density, 300.0)


def test_concave_object_is_decomposed_and_cached(tmp_path, monkeypatch):
    mesh = l_shape()
    parts, method = decompose.convex_parts(mesh, cache_dir=tmp_path)
    assert method == "coacd" and len(parts) >= 2
    entries = list(tmp_path.glob("*.npz"))
    assert len(entries) == 1 and not list(tmp_path.glob("*.tmp"))

    def boom(*a, **k):
        raise AssertionError("CoACD ran again despite a cache entry")

    monkeypatch.setattr(decompose, "_run_coacd", boom)
    again, _ = decompose.convex_parts(mesh, cache_dir=tmp_path)
    assert len(again) == len(parts)
    for p, q in zip(parts, again):
        np.testing.assert_array_equal(p, q)
    # Other settings are another entry: recomputation is attempted.
    with pytest.raises(AssertionError):
        decompose.convex_parts(mesh, cache_dir=tmp_path, settings=decompose.DecompositionSettings(threshold=0.1))


def test_corrupt_cache_entry_is_recomputed(tmp_path):
    mesh = l_shape()
    parts, _ = decompose.convex_parts(mesh, cache_dir=tmp_path)
    entry = next(tmp_path.glob("*.npz"))
    entry.write_bytes(entry.read_bytes()[:50])  # as if cut off by a crash of another tool
    again, method = decompose.convex_parts(mesh, cache_dir=tmp_path)
    assert method == "coacd" and len(again) == len(parts)


def test_killed_decomposition_leaves_no_entry(tmp_path):
    """SIGKILL a process in the middle of CoACD: the cache holds no entry, and a rerun works."""
    mesh = l_shape()
    mesh_path = tmp_path / "l.stl"
    mesh.export(mesh_path)
    cache = tmp_path / "cache"
    code = (
        "import time, trimesh, qdgset.objects.decompose as d\n"
        "orig = d._run_coacd\n"
        "def slow(m, s):\n    r = orig(m, s); print('done', flush=True); time.sleep(60); return r\n"
        "d._run_coacd = slow\n"
        f"d.convex_parts(trimesh.load({str(mesh_path)!r}), cache_dir={str(cache)!r})\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "done"
    proc.kill()
    proc.wait()
    assert not cache.exists() or not list(cache.glob("*.npz"))
    parts, method = decompose.convex_parts(trimesh.load(mesh_path), cache_dir=cache)
    assert method == "coacd" and parts


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def test_bad_meshes_end_in_clear_errors(tmp_path):
    cases = {
        "empty.obj": b"",
        "garbage.stl": os.urandom(3000),
        "text.obj": b"this is not a mesh\nat all\n",
        "nan.obj": b"v nan 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 2 4\nf 2 3 4\n",
        "flat.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n",
    }
    for name, data in cases.items():
        with pytest.raises(MeshError) as info:
            prepare_object(_write(tmp_path / name, data))
        assert name in str(info.value)
    with pytest.raises(MeshError, match="no such file"):
        prepare_object(tmp_path / "missing.stl")
    with pytest.raises(MeshError):
        prepare_object(tmp_path)  # a folder


def test_huge_mesh_is_refused(tmp_path):
    n = 2_000_000
    path = tmp_path / "huge.stl"
    rng = np.random.default_rng(0)
    tri = np.zeros(n, dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    tri["v"] = rng.random((n, 3, 3), dtype=np.float32) * 0.1
    with open(path, "wb") as f:
        f.write(b"\0" * 80 + struct.pack("<I", n))
        tri.tofile(f)
    with pytest.raises(MeshError, match="faces"):
        prepare_object(path)


def test_bad_physical_parameters():
    box = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    for kw in ({"mass": -1.0}, {"mass": float("nan")}, {"density": 0.0}, {"friction": -0.5}):
        with pytest.raises(MeshError):
            prepare_object(box, **kw)
