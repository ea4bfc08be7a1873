"""Rescale a set of objects so that its size distribution matches a reference one.

QDGset rescales ShapeNet objects (normalised to a unit diagonal, so their sizes mean nothing) so
that their size distribution matches YCB's. The mapping here is a quantile mapping: the object of
rank ``r`` among ``n`` (ties share their mean rank) sits at probability ``u = (r - 1/2) / n`` of the
source distribution and is given the reference distribution's ``u``-quantile (Hazen plotting
positions, linear between reference values). Each object gets one isotropic factor, applied about
the mesh-frame origin (``v' = s v``), so shapes and frames stay what they were, only larger or
smaller. The size is the bounding-box diagonal (default) or the largest extent, in metres.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.stats import rankdata

from qdgset.errors import ConfigError

#: Size measures: name -> (function of the 3 extents, axis label).
MEASURES = {
    "diagonal": (lambda e: float(np.linalg.norm(e)), "bounding-box diagonal (m)"),
    "max_extent": (lambda e: float(np.max(e)), "largest extent (m)"),
}


def object_size(mesh_or_extents: trimesh.Trimesh | Sequence[float], measure: str = "diagonal") -> float:
    """Size of a mesh (or of axis-aligned extents) in metres: ``diagonal`` or ``max_extent``."""
    if measure not in MEASURES:
        raise ConfigError(f"unknown size measure {measure!r} (use {', '.join(MEASURES)})")
    e = mesh_or_extents.extents if isinstance(mesh_or_extents, trimesh.Trimesh) else mesh_or_extents
    return MEASURES[measure][0](np.asarray(e, dtype=float))


def _sizes(values, what: str) -> np.ndarray:
    a = np.asarray(list(values), dtype=float).ravel()
    if a.size == 0:
        raise ConfigError(f"{what}: no sizes given")
    if not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ConfigError(f"{what}: sizes must be positive finite numbers of metres")
    return a


def quantile_map(sizes: Iterable[float], reference: Iterable[float]) -> np.ndarray:
    """Target size of each of ``sizes`` under the quantile mapping onto ``reference`` (metres)."""
    s = _sizes(sizes, "source")
    ref = np.sort(_sizes(reference, "reference"))
    u = (rankdata(s, method="average") - 0.5) / s.size
    if ref.size == 1:
        return np.full_like(s, ref[0])
    # Hazen positions of the sorted reference values, linear in between, clamped at the ends
    pos = (np.arange(ref.size) + 0.5) / ref.size
    return np.interp(u, pos, ref)


@dataclass
class RescaleResult:
    """Sizes before and after, and each object's factor (after = factor * before)."""

    names: list[str]
    sizes_before: np.ndarray
    sizes_after: np.ndarray
    factors: np.ndarray
    reference: np.ndarray
    measure: str = "diagonal"
    reference_name: str = "reference"
    source_name: str = "source"
    by_name: dict = field(init=False, repr=False)

    def __post_init__(self):
        self.by_name = dict(zip(self.names, (float(f) for f in self.factors)))

    def factor(self, name: str) -> float:
        return self.by_name[name]

    def to_dict(self) -> dict:
        return {
            "measure": self.measure,
            "reference": self.reference_name,
            "source": self.source_name,
            "objects": [
                {"name": n, "size_before": float(b), "size_after": float(a), "factor": float(f)}
                for n, b, a, f in zip(self.names, self.sizes_before, self.sizes_after, self.factors)
            ],
        }


def rescale_to_reference(
    sizes: Mapping[str, float] | Sequence[float],
    reference: Mapping[str, float] | Sequence[float],
    *,
    measure: str = "diagonal",
    source_name: str = "source",
    reference_name: str = "reference",
) -> RescaleResult:
    """Factors mapping the source ``sizes`` (``{name: size}`` or a sequence) onto ``reference``'s
    size distribution by quantile mapping. Sizes are in metres, measured as ``measure``."""
    if measure not in MEASURES:
        raise ConfigError(f"unknown size measure {measure!r} (use {', '.join(MEASURES)})")
    if isinstance(sizes, Mapping):
        names = [str(k) for k in sizes]
        before = _sizes(sizes.values(), source_name)
    else:
        before = _sizes(sizes, source_name)
        names = [str(i) for i in range(before.size)]
    ref = _sizes(reference.values() if isinstance(reference, Mapping) else reference, reference_name)
    after = quantile_map(before, ref)
    return RescaleResult(
        names=names,
        sizes_before=before,
        sizes_after=after,
        factors=after / before,
        reference=ref,
        measure=measure,
        source_name=source_name,
        reference_name=reference_name,
    )


def sizes_of(meshes: Mapping[str, trimesh.Trimesh | Sequence[float]], measure: str = "diagonal") -> dict[str, float]:
    """``{name: size}`` of meshes or extents."""
    return {name: object_size(m, measure) for name, m in meshes.items()}


def entry_sizes(entries: Iterable, measure: str = "diagonal", **load_kwargs) -> dict[str, float]:
    """``{entry.name: size}`` of source entries (loads each mesh; keyword arguments go to the loader)."""
    return {e.name: object_size(e.load(**load_kwargs)[0], measure) for e in entries}


def scale_mesh(mesh: trimesh.Trimesh, factor: float) -> trimesh.Trimesh:
    """A copy of ``mesh`` scaled by ``factor`` about the mesh-frame origin."""
    if not (np.isfinite(factor) and factor > 0):
        raise ConfigError(f"scale factor must be positive, got {factor}")
    return trimesh.Trimesh(np.asarray(mesh.vertices) * float(factor), np.asarray(mesh.faces), process=False)


def plot_size_distributions(
    result: RescaleResult,
    path: str | os.PathLike | None = None,
    *,
    bins: int = 30,
    title: str | None = None,
):
    """Histogram (log size axis) and cumulative distribution of the reference, the source before
    and the source after rescaling. Saved as PNG to ``path`` when given; returns the Figure (Agg)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    label = MEASURES[result.measure][1]
    series = [
        (f"{result.reference_name} (reference, n={result.reference.size})", result.reference, "black"),
        (f"{result.source_name} before (n={result.sizes_before.size})", result.sizes_before, "tab:red"),
        (f"{result.source_name} after", result.sizes_after, "tab:blue"),
    ]
    allv = np.concatenate([s for _, s, _ in series])
    lo, hi = float(allv.min()), float(allv.max())
    if hi <= lo:
        lo, hi = lo / 1.5, hi * 1.5
    edges = np.geomspace(lo * 0.95, hi * 1.05, bins + 1)

    fig = Figure(figsize=(10, 4), layout="constrained")
    FigureCanvasAgg(fig)
    ax_h, ax_c = fig.subplots(1, 2)
    for lbl, vals, color in series:
        ax_h.hist(vals, bins=edges, histtype="step", linewidth=1.6, color=color, label=lbl, density=True)
        xs = np.sort(vals)
        ax_c.step(xs, np.arange(1, xs.size + 1) / xs.size, where="post", color=color, label=lbl)
    ax_h.set_xscale("log")
    ax_h.set_xlabel(label)
    ax_h.set_ylabel("probability density (1/m)")
    ax_h.set_title("size distribution")
    ax_c.set_xscale("log")
    ax_c.set_xlabel(label)
    ax_c.set_ylabel("cumulative fraction of objects")
    ax_c.set_title("cumulative distribution")
    ax_c.set_ylim(0, 1.02)
    ax_c.legend(loc="lower right", fontsize=8)
    if title:
        fig.suptitle(title)
    if path is not None:
        fig.savefig(os.fspath(path), dpi=100, format="png")
    return fig
