"""Convex decomposition of object meshes for simulation, cached on disk by content.

A mesh whose volume fills its convex hull (watertight and ≥ ``CONVEX_FILL`` of the hull volume) is
simulated as its hull; any other mesh goes through CoACD. Results are cached under
``cache_dir/<sha256 of vertices, faces and settings>.npz``, written to a temporary file and moved
into place atomically, so a killed process never leaves a half-written entry and a second run
reuses the first one's work.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import trimesh

from qdgset.atomic import write_bytes_atomic
from qdgset.util import cache_root

#: A watertight mesh filling at least this fraction of its convex hull is treated as convex.
CONVEX_FILL = 0.97


@dataclass(frozen=True)
class DecompositionSettings:
    """CoACD settings (see coacd.run_coacd); ``threshold`` is the concavity tolerance (smaller = more parts)."""

    threshold: float = 0.05
    max_convex_hull: int = 32
    preprocess_resolution: int = 40
    resolution: int = 1000
    mcts_iterations: int = 60
    mcts_nodes: int = 15
    mcts_max_depth: int = 2
    max_hull_vertices: int = 64
    seed: int = 0


def default_cache_dir() -> Path:
    """``$QDGSET_CACHE`` or ``~/.cache/qdgset``, subfolder ``decomp``."""
    return cache_root() / "decomp"


def mesh_digest(mesh: trimesh.Trimesh, extra: dict | None = None) -> str:
    """SHA-256 of the mesh geometry (float64 vertices, int64 faces) and optional settings."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    if extra:
        h.update(json.dumps(extra, sort_keys=True).encode())
    return h.hexdigest()


def is_convex_enough(mesh: trimesh.Trimesh) -> bool:
    """True where the hull is a faithful collision shape: watertight and filling its hull."""
    if not mesh.is_watertight:
        return False
    hull_vol = float(mesh.convex_hull.volume)
    return hull_vol > 0 and abs(float(mesh.volume)) / hull_vol >= CONVEX_FILL


def convex_parts(
    mesh: trimesh.Trimesh,
    *,
    method: str = "auto",
    settings: DecompositionSettings | None = None,
    cache_dir: str | os.PathLike | None = None,
) -> tuple[list[np.ndarray], str]:
    """Convex pieces of ``mesh`` as a list of (k,3) vertex arrays in the mesh frame, and the method used.

    ``method``: ``"auto"`` (hull if convex enough, else CoACD), ``"hull"`` or ``"coacd"``.
    """
    settings = settings or DecompositionSettings()
    if method not in ("auto", "hull", "coacd"):
        raise ValueError(f"unknown decomposition method {method!r} (auto, hull or coacd)")
    if method == "hull" or (method == "auto" and is_convex_enough(mesh)):
        return [np.asarray(mesh.convex_hull.vertices, dtype=np.float64)], "hull"

    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    key = mesh_digest(mesh, {"coacd": asdict(settings)})
    entry = cache / f"{key}.npz"
    if entry.exists():
        try:
            with np.load(entry, allow_pickle=False) as z:  # a shared cache holds data only
                counts = z["counts"]
                verts = z["vertices"]
            splits = np.cumsum(counts)[:-1]
            return [np.array(p) for p in np.split(verts, splits)], "coacd"
        except Exception:
            entry.unlink(missing_ok=True)  # unreadable entry: recompute
    parts = _run_coacd(mesh, settings)
    cache.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, counts=np.array([len(p) for p in parts]), vertices=np.concatenate(parts))
    write_bytes_atomic(entry, buf.getvalue())
    return parts, "coacd"


def _run_coacd(mesh: trimesh.Trimesh, s: DecompositionSettings) -> list[np.ndarray]:
    import coacd

    coacd.set_log_level("error")
    cm = coacd.Mesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32))
    result = coacd.run_coacd(
        cm,
        threshold=s.threshold,
        max_convex_hull=s.max_convex_hull,
        preprocess_mode="auto",
        preprocess_resolution=s.preprocess_resolution,
        resolution=s.resolution,
        mcts_nodes=s.mcts_nodes,
        mcts_iterations=s.mcts_iterations,
        mcts_max_depth=s.mcts_max_depth,
        max_ch_vertex=s.max_hull_vertices,
        seed=s.seed,
    )
    parts = []
    for verts, _faces in result:
        v = np.asarray(verts, dtype=np.float64)
        if len(v) >= 4 and np.linalg.matrix_rank(v - v.mean(0), tol=1e-9) == 3:
            parts.append(v)
    if not parts:
        parts = [np.asarray(mesh.convex_hull.vertices, dtype=np.float64)]
    return parts
