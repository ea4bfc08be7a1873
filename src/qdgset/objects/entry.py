"""One object of a source, not loaded yet: :class:`ObjectEntry`.

Kept apart from :mod:`qdgset.objects.sources` (the adapters that enumerate public object sets) so
that the built-in set (:mod:`qdgset.objects.builtin`) and the adapters can both make entries
without importing each other.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import trimesh

from qdgset.objects.load import MeshReport, load_object_mesh


@dataclass
class ObjectEntry:
    """One object of a source, not loaded. ``units``/``scale`` say how to read its file into metres."""

    name: str
    path: Path
    source: str
    mass: float | None = None  # kg, where the source gives one
    category: str | None = None
    units: str = "m"  # passed to load_object_mesh: "m", "mm", "cm", "in" or "auto"
    scale: float = 1.0  # extra factor on the file coordinates (ShapeNetSem's unit, a rescale factor)
    extra: dict = field(default_factory=dict)
    #: 3x3 rotation applied to the loaded mesh (ShapeNetSem: its ``up``/``front`` axes to +z/-y), or None
    rotation: list | None = None

    @property
    def uid(self) -> str:
        """``source/name``, unique across sources."""
        return f"{self.source}/{self.name}"

    def load(self, **kwargs) -> tuple[trimesh.Trimesh, MeshReport]:
        """Load, check and repair the mesh in metres (keyword arguments go to load_object_mesh)."""
        kwargs.setdefault("units", self.units)
        kwargs.setdefault("scale", self.scale)
        mesh, report = load_object_mesh(self.path, **kwargs)
        if self.rotation is not None:
            import numpy as np

            T = np.eye(4)
            T[:3, :3] = np.asarray(self.rotation, dtype=float)
            mesh = mesh.copy()
            mesh.apply_transform(T)
        return mesh, report

    def to_dict(self) -> dict:
        d = asdict(self)
        d["path"] = str(self.path)
        return d
