"""Depth-sensor noise, seeded and off by default (docs/observations.md, "Noise").

``kinect`` (the only model): an axial Gaussian whose standard deviation grows with depth,
``sigma(z) = sigma0 + sigma2 (z - z0)^2`` (Nguyen, Izadi and Lovell, 3DIMPVT 2012, measured
``0.0012 + 0.0019 (z - 0.4)^2`` m on a Kinect), dropout of pixels seen at grazing angles (linearly
from ``grazing_start`` to ``grazing_end`` between the ray and the surface normal) and of pixels on
depth edges (``edge_dropout`` probability where a 4-neighbour is empty or differs by more than
``edge_jump`` m), then quantisation of depth to steps of ``quant_1m z^2`` (a disparity sensor's
resolution). Each view's noise is drawn from ``(seed, view index)`` only.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from qdgset.errors import ConfigError

NOISE_MODELS = ("none", "kinect")


@dataclass(frozen=True)
class NoiseModel:
    """A noise model and its parameters (units: metres, degrees)."""

    kind: str = "none"
    sigma0: float = 0.0012
    sigma2: float = 0.0019
    z0: float = 0.4
    grazing_start: float = 70.0
    grazing_end: float = 85.0
    edge_dropout: float = 0.5
    edge_jump: float = 0.01
    quant_1m: float = 0.0025

    def __post_init__(self) -> None:
        if self.kind not in NOISE_MODELS:
            raise ConfigError(f"unknown noise model {self.kind!r}; known: {', '.join(NOISE_MODELS)}")
        if not (0.0 <= self.edge_dropout <= 1.0):
            raise ConfigError("edge_dropout must be a probability in [0, 1]")
        if not (0.0 <= self.grazing_start < self.grazing_end <= 90.0):
            raise ConfigError("need 0 <= grazing_start < grazing_end <= 90 degrees")

    @classmethod
    def parse(cls, text: str | None) -> "NoiseModel":
        """``none``, ``kinect`` or ``kinect:sigma0=0.002,edge_dropout=0.3`` (a model with parameters)."""
        if not text:
            return cls()
        kind, _, params = str(text).partition(":")
        kw: dict = {"kind": kind.strip()}
        names = {f.name for f in fields(cls)} - {"kind"}
        for item in filter(None, (p.strip() for p in params.split(","))):
            key, _, value = item.partition("=")
            if key.strip() not in names:
                raise ConfigError(f"noise parameter {key.strip()!r} unknown; known: {', '.join(sorted(names))}")
            try:
                kw[key.strip()] = float(value)
            except ValueError as exc:
                raise ConfigError(f"noise parameter {key.strip()}: {value!r} is not a number") from exc
        return cls(**kw)

    def to_dict(self) -> dict:
        return asdict(self) if self.kind != "none" else {"kind": "none"}

    def apply(self, depth: np.ndarray, rows: np.ndarray, cols: np.ndarray, points: np.ndarray, normals: np.ndarray,
              rng: np.random.Generator) -> np.ndarray:
        """Noisy depth values (n,) of the hit pixels (0 = dropped)."""
        z = points[:, 2].copy()
        if self.kind == "none" or len(z) == 0:
            return z
        ray = points / np.linalg.norm(points, axis=1, keepdims=True)
        cos = np.abs(np.sum(ray * normals, axis=1))
        angle = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
        p_graze = np.clip((angle - self.grazing_start) / (self.grazing_end - self.grazing_start), 0.0, 1.0)
        keep = rng.random(len(z)) >= p_graze
        keep &= ~(_edges(depth, rows, cols, self.edge_jump) & (rng.random(len(z)) < self.edge_dropout))
        z = z + rng.normal(size=len(z)) * (self.sigma0 + self.sigma2 * (z - self.z0) ** 2)
        if self.quant_1m > 0:
            step = self.quant_1m * z ** 2
            z = np.round(z / step) * step
        z[~keep | (z <= 0) | ~np.isfinite(z)] = 0.0
        return z


def _edges(depth: np.ndarray, rows: np.ndarray, cols: np.ndarray, jump: float) -> np.ndarray:
    """Per hit pixel: a 4-neighbour is empty (or outside the image) or differs by more than ``jump``."""
    padded = np.pad(depth, 1)
    z = depth[rows, cols]
    edge = np.zeros(len(rows), dtype=bool)
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        nb = padded[rows + 1 + dr, cols + 1 + dc]
        edge |= (nb <= 0) | (np.abs(nb - z) > jump)
    return edge


def noise_rng(seed: int, key: int, view: int) -> np.random.Generator:
    """The generator of one view's noise: ``(seed, object key, view index)``, never the batch."""
    return np.random.default_rng([int(seed), int(key) & 0xFFFFFFFF, int(view), 0x0B5E])


