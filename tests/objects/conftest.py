"""Shared fixtures of the objects-layer tests: the YCB reference folder, pybullet_data, an
isolated object cache, and a corpus of malformed mesh files generated in tmp_path."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import trimesh


def shared_dir() -> Path:
    env = os.environ.get("QDGSET_SHARED")
    if env:
        return Path(env)
    return (Path(__file__).resolve().parents[2] / ".." / "shared").resolve()


@pytest.fixture(scope="session")
def ycb_dir() -> Path:
    d = shared_dir() / "objects" / "ycb"
    if not d.is_dir() or not any(d.glob("*.stl")):
        pytest.skip(f"YCB reference meshes not found at {d} (set QDGSET_SHARED to the shared folder)")
    return d


@pytest.fixture(scope="session")
def pybullet_data_dir() -> Path:
    pybullet_data = pytest.importorskip("pybullet_data", reason="pybullet (pybullet_data) is not installed")
    return Path(pybullet_data.getDataPath())


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path, monkeypatch):
    """Built-in procedural shapes are written under tmp, never to the user's cache."""
    monkeypatch.setenv("QDGSET_CACHE", str(tmp_path / "cache"))


@pytest.fixture
def box() -> trimesh.Trimesh:
    """A closed 5 x 6 x 7 cm box, off the origin."""
    m = trimesh.creation.box(extents=(0.05, 0.06, 0.07))
    m.apply_translation((0.01, -0.02, 0.03))
    return m


def write_binary_stl(path: Path, triangles: np.ndarray) -> None:
    """(n,3,3) float triangles as binary STL, vectorised (no per-face Python)."""
    tri = np.asarray(triangles, dtype=np.float32)
    rec = np.zeros(len(tri), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = tri
    with open(path, "wb") as fh:
        fh.write(b"qdgset test".ljust(80, b"\0"))
        fh.write(np.uint32(len(tri)).tobytes())
        rec.tofile(fh)


def grid_triangles(n: int) -> np.ndarray:
    """A wavy n x n grid of squares, 2 n^2 triangles, 1 m across."""
    x = np.linspace(0.0, 1.0, n + 1, dtype=np.float32)
    gx, gy = np.meshgrid(x, x, indexing="ij")
    gz = 0.01 * np.sin(7 * gx) * np.cos(5 * gy)
    p = np.stack([gx, gy, gz], axis=-1)
    a, b, c, d = p[:-1, :-1], p[1:, :-1], p[1:, 1:], p[:-1, 1:]
    t1 = np.stack([a, b, c], axis=-2).reshape(-1, 3, 3)
    t2 = np.stack([a, c, d], axis=-2).reshape(-1, 3, 3)
    return np.concatenate([t1, t2])


@pytest.fixture(scope="session")
def huge_stl(tmp_path_factory):
    """A real 2,000,000-triangle binary STL (100 MB), written once per session and deleted after."""
    path = tmp_path_factory.mktemp("huge") / "grid_2M.stl"
    write_binary_stl(path, grid_triangles(1000))
    yield path
    path.unlink(missing_ok=True)


@pytest.fixture
def corpus(tmp_path, box):
    """name -> path of malformed (and a few fine-but-repairable) mesh files."""
    d = tmp_path / "corpus"
    d.mkdir()
    rng = np.random.default_rng(1234)
    out: dict[str, Path] = {}

    def put(name: str, data: bytes | str) -> Path:
        p = d / name
        p.write_bytes(data.encode() if isinstance(data, str) else data)
        out[name] = p
        return p

    stl = trimesh.exchange.stl.export_stl(box)
    put("truncated.stl", stl[: len(stl) // 2])
    ascii_stl = trimesh.exchange.stl.export_stl_ascii(box)
    put("truncated_ascii.stl", ascii_stl[: len(ascii_stl) // 3])
    ply = trimesh.exchange.ply.export_ply(box, encoding="binary")
    put("truncated.ply", ply[: len(ply) - 40])
    glb = trimesh.Scene(box).export(file_type="glb")
    put("truncated.glb", glb[: len(glb) // 2])
    for ext in ("stl", "obj", "ply", "off", "glb", "gltf"):
        put(f"garbage.{ext}", rng.bytes(4096))
    put("empty.obj", b"")
    put("notes.txt", "shopping list: milk, eggs\n")
    put("prose.obj", "This is a README that someone saved with an .obj extension.\nNothing here is a mesh.\n")
    put(
        "nan.obj",
        "v 0 0 0\nv 0.05 0 0\nv 0 0.05 nan\nv 0 0 0.05\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n",
    )
    put("inf.obj", "v 0 0 0\nv 0.05 0 0\nv 0 inf 0\nv 0 0 0.05\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    put("bad_index.obj", "v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\nf 1 2 3\nf 1 2 4\nf 1 3 99\n")
    flat = trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], [[0, 1, 2], [1, 3, 2]])
    put("flat.stl", trimesh.exchange.stl.export_stl(flat))
    put("tiny.stl", trimesh.exchange.stl.export_stl(trimesh.creation.box(extents=(1e-5,) * 3)))
    put("millimetres.stl", trimesh.exchange.stl.export_stl(trimesh.creation.box(extents=(50, 60, 70))))
    put("points.ply", trimesh.exchange.ply.export_ply(trimesh.PointCloud(rng.random((20, 3)) * 0.1)))

    inverted = box.copy()
    inverted.invert()
    put("inverted.stl", trimesh.exchange.stl.export_stl(inverted))
    mixed = box.faces.copy()
    mixed[[1, 4, 7]] = mixed[[1, 4, 7]][:, ::-1]
    put("mixed_winding.obj", trimesh.exchange.obj.export_obj(trimesh.Trimesh(box.vertices, mixed, process=False)))
    put("hole.obj", trimesh.exchange.obj.export_obj(trimesh.Trimesh(box.vertices, box.faces[1:], process=False)))
    dup = np.vstack([box.faces, box.faces[:3], [[0, 0, 1]]])  # 3 duplicates, 1 degenerate
    put("duplicates.obj", trimesh.exchange.obj.export_obj(trimesh.Trimesh(box.vertices, dup, process=False)))
    # a box with a fin: one extra triangle on an existing edge makes that edge non-manifold
    e = box.edges_unique[0]
    fin_v = np.vstack([box.vertices, box.vertices[e].mean(0) + [0.03, 0.04, 0.05]])
    fin_f = np.vstack([box.faces, [[e[0], e[1], len(box.vertices)]]])
    put("non_manifold.obj", trimesh.exchange.obj.export_obj(trimesh.Trimesh(fin_v, fin_f, process=False)))
    return out
