"""Object augmentation by anisotropic scaling (QDGset §object augmentation).

Augmentation ``k`` of an object scales it by ``D = diag(a1, a2, a3)``, each ``ai ~ U[lo, hi]``
(default [0.5, 1.5]), about its centre ``c``, the centre of its **axis-aligned bounding box** in
the mesh frame:

    v' = c + D (v - c),    i.e.  T = [[D, c - D c], [0, 0, 0, 1]]  (4x4, applied to points)

The augmented mesh is expressed in the original mesh frame (the same origin and axes). ``T`` is not
rigid, so a grasp pose cannot simply be multiplied by it: grasp transfer
(:mod:`qdgset.pipeline.bootstrap`) moves each grasp's pad centre with ``T`` and keeps its
orientation.

The factors of augmentation ``k`` come from ``numpy.random.default_rng(SeedSequence([seed, k]))``
(or ``[seed, key, k]`` with an object ``key``), so augmentation ``k`` is the same whether 3 or 10
are asked for, and independent of any other random stream.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
import trimesh

from qdgset.errors import ConfigError

#: The paper's range of scale factors.
DEFAULT_RANGE = (0.5, 1.5)


def bbox_center(mesh: trimesh.Trimesh) -> np.ndarray:
    """Centre of the axis-aligned bounding box of ``mesh`` (mesh frame, metres)."""
    b = np.asarray(mesh.bounds, dtype=float)
    return 0.5 * (b[0] + b[1])


def _check_range(low: float, high: float) -> tuple[float, float]:
    lo, hi = float(low), float(high)
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo <= hi):
        raise ConfigError(f"augmentation range must satisfy 0 < LO <= HI, got [{low}, {high}]")
    return lo, hi


def _key_int(key: str) -> int:
    return int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little")


def augmentation_factors(
    seed: int, index: int, low: float = DEFAULT_RANGE[0], high: float = DEFAULT_RANGE[1], *, key: str | None = None
) -> np.ndarray:
    """The three scale factors of augmentation ``index`` (deterministic from ``seed``, ``key``, ``index``)."""
    lo, hi = _check_range(low, high)
    try:
        seed, index = int(seed), int(index)
    except (TypeError, ValueError):
        raise ConfigError(f"seed and index must be integers, got {seed!r}, {index!r}") from None
    if seed < 0 or index < 0:
        raise ConfigError(f"seed and index must be non-negative, got {seed}, {index}")
    entropy = [seed, index] if key is None else [seed, _key_int(key), index]
    rng = np.random.default_rng(np.random.SeedSequence(entropy))
    return rng.uniform(lo, hi, size=3)


def augmentation_matrix(factors, center) -> np.ndarray:
    """4x4 affine ``T`` with ``T @ [v, 1] = [c + D (v - c), 1]``, ``D = diag(factors)``."""
    d = np.asarray(factors, dtype=float).reshape(3)
    c = np.asarray(center, dtype=float).reshape(3)
    if not (np.all(np.isfinite(d)) and np.all(d > 0)):
        raise ConfigError(f"scale factors must be positive, got {d.tolist()}")
    T = np.eye(4)
    T[:3, :3] = np.diag(d)
    T[:3, 3] = c - d * c
    return T


@dataclass
class Augmentation:
    """One augmented object: index, seed, factors, centre (m), the 4x4 matrix and the mesh."""

    index: int
    seed: int
    factors: np.ndarray
    center: np.ndarray
    matrix: np.ndarray
    mesh: trimesh.Trimesh | None = None
    key: str | None = None

    @property
    def linear(self) -> np.ndarray:
        """The 3x3 part ``D`` (what the grasp file's ``run/augmentation`` stores)."""
        return self.matrix[:3, :3].copy()

    def to_dict(self) -> dict:
        d = {
            "index": int(self.index),
            "seed": int(self.seed),
            "factors": [float(x) for x in self.factors],
            "center": [float(x) for x in self.center],
            "matrix": [[float(x) for x in row] for row in self.matrix],  # row-major
        }
        if self.key is not None:
            d["key"] = self.key
        return d


def augment_mesh(
    mesh: trimesh.Trimesh,
    index: int,
    *,
    seed: int = 0,
    low: float = DEFAULT_RANGE[0],
    high: float = DEFAULT_RANGE[1],
    key: str | None = None,
) -> Augmentation:
    """Augmentation ``index`` of ``mesh`` (the input is not modified)."""
    f = augmentation_factors(seed, index, low, high, key=key)
    c = bbox_center(mesh)
    T = augmentation_matrix(f, c)
    v = np.asarray(mesh.vertices, dtype=float)
    out = trimesh.Trimesh(c + (v - c) * f, np.asarray(mesh.faces), process=False)
    return Augmentation(index=int(index), seed=int(seed), factors=f, center=c, matrix=T, mesh=out, key=key)


def augment_object(
    mesh: trimesh.Trimesh,
    n: int,
    *,
    seed: int = 0,
    low: float = DEFAULT_RANGE[0],
    high: float = DEFAULT_RANGE[1],
    key: str | None = None,
    start: int = 0,
) -> list[Augmentation]:
    """Augmentations ``start`` … ``start + n - 1`` of ``mesh``."""
    if int(n) < 0:
        raise ConfigError(f"number of augmentations must be >= 0, got {n}")
    _check_range(low, high)
    return [augment_mesh(mesh, k, seed=seed, low=low, high=high, key=key) for k in range(int(start), int(start) + int(n))]
