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
    scale: float = 1.0  # extra factor on the file coordinates (ShapeNetSem's unit)
    extra: dict = field(default_factory=dict)

    @property
    def uid(self) -> str:
        """``source/name``, unique across sources."""
        return f"{self.source}/{self.name}"

    def load(self, **kwargs) -> tuple[trimesh.Trimesh, MeshReport]:
        """Load, check and repair the mesh in metres (keyword arguments go to load_object_mesh)."""
        kwargs.setdefault("units", self.units)
        kwargs.setdefault("scale", self.scale)
        return load_object_mesh(self.path, **kwargs)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["path"] = str(self.path)
        return d
