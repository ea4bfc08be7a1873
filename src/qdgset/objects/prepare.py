"""An object ready for simulation: its mesh, convex collision parts and rigid-body properties.

All quantities in the object mesh frame, SI units. Mass comes from a given mass or from a density
(default :data:`DEFAULT_DENSITY`, a typical household plastic/cardboard average) times the volume;
the centre of mass and inertia come from the mesh (or from its convex parts where the mesh is not
watertight, as scans often are).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from qdgset.errors import MeshError
from qdgset.objects.decompose import DecompositionSettings, convex_parts, mesh_digest
from qdgset.objects.load import DEFAULT_MAX_FACES, check_mesh, load_mesh

#: Density used when no mass is given (kg/m³).
DEFAULT_DENSITY = 400.0
#: Coulomb friction coefficient of the object surface when none is given.
DEFAULT_FRICTION = 1.0


@dataclass
class PreparedObject:
    """A rigid object for the grasp trial (object mesh frame, metres, kilograms)."""

    name: str
    mesh: trimesh.Trimesh
    parts: list[np.ndarray]
    mass: float
    com: np.ndarray
    inertia: np.ndarray  # 3x3 about the centre of mass, object-frame axes (kg·m²)
    friction: float = DEFAULT_FRICTION
    density: float = DEFAULT_DENSITY
    scale: float = 1.0
    decomposition: str = "hull"
    mesh_path: str | None = None
    digest: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def extents(self) -> np.ndarray:
        """Axis-aligned extents of the mesh (m)."""
        return np.asarray(self.mesh.extents, dtype=float)

    @property
    def center(self) -> np.ndarray:
        """Centre of the axis-aligned bounding box in the object frame (m)."""
        b = np.asarray(self.mesh.bounds)
        return 0.5 * (b[0] + b[1])


def prepare_object(
    mesh: str | os.PathLike | trimesh.Trimesh,
    *,
    mass: float | None = None,
    density: float | None = None,
    friction: float = DEFAULT_FRICTION,
    decomposition: str = "auto",
    settings: DecompositionSettings | None = None,
    cache_dir: str | os.PathLike | None = None,
    name: str | None = None,
    max_faces: int = DEFAULT_MAX_FACES,
) -> PreparedObject:
    """Load (if a path), check, decompose and weigh an object.

    ``mass`` (kg) wins over ``density`` (kg/m³); with neither, :data:`DEFAULT_DENSITY` is used.
    ``decomposition`` is ``auto`` (hull when convex, else CoACD), ``hull`` or ``coacd``.
    """
    path: str | None = None
    if isinstance(mesh, trimesh.Trimesh):
        tm = mesh
        check_mesh(tm, name=name or "mesh", max_faces=max_faces)
    else:
        path = str(mesh)
        tm = load_mesh(mesh, max_faces=max_faces)
    if mass is not None and not (np.isfinite(mass) and mass > 0):
        raise MeshError(f"mass must be a positive number of kilograms, got {mass}")
    if density is not None and not (np.isfinite(density) and density > 0):
        raise MeshError(f"density must be a positive number of kg/m³, got {density}")
    if not (np.isfinite(friction) and friction >= 0):
        raise MeshError(f"friction must be a non-negative number, got {friction}")

    parts, method = convex_parts(tm, method=decomposition, settings=settings, cache_dir=cache_dir)
    volume, com, inertia_unit = _mass_properties(tm, parts)
    if mass is None:
        density = DEFAULT_DENSITY if density is None else float(density)
        mass = density * volume
    else:
        mass = float(mass)
        density = mass / volume
    inertia = inertia_unit * mass
    return PreparedObject(
        name=name or (Path(path).stem if path else "object"),
        mesh=tm,
        parts=parts,
        mass=float(mass),
        com=com,
        inertia=inertia,
        friction=float(friction),
        density=float(density),
        decomposition=method,
        mesh_path=path,
        digest=mesh_digest(tm),
    )


def prepare_augmented(
    mesh: trimesh.Trimesh,
    core_parts: list[np.ndarray],
    factors,
    center,
    *,
    mass: float | None = None,
    density: float | None = None,
    friction: float = DEFAULT_FRICTION,
    name: str = "object",
    core_decomposition: str = "hull",
    mesh_path: str | None = None,
) -> PreparedObject:
    """The PreparedObject of an augmentation (docs/method.md, "Object augmentation"): ``mesh`` is the
    augmented mesh, its convex parts are the core's ``core_parts`` mapped through
    ``v' = center + D (v - center)``, ``D = diag(factors)`` (an affine map keeps parts convex, so no
    second convex decomposition is needed).

    ``mass`` (kg) wins: the density is then ``mass / volume`` unless ``density`` is given too (a
    caller that keeps the core's density and scales its mass by ``a1 a2 a3``). Without ``mass``,
    the mass is ``density`` (default :data:`DEFAULT_DENSITY`) times the volume.
    """
    d, c = np.asarray(factors, dtype=float), np.asarray(center, dtype=float)
    parts = [c + (np.asarray(p, dtype=float) - c) * d for p in core_parts]
    volume, com, inertia_unit = _mass_properties(mesh, parts)
    if mass is not None:
        mass = float(mass)
        density = mass / volume if density is None else float(density)
    else:
        density = DEFAULT_DENSITY if density is None else float(density)
        mass = density * volume
    return PreparedObject(
        name=name,
        mesh=mesh,
        parts=parts,
        mass=mass,
        com=com,
        inertia=inertia_unit * mass,
        friction=friction,
        density=density,
        decomposition=f"{core_decomposition} of the core, scaled",
        mesh_path=mesh_path,
        digest=mesh_digest(mesh),
    )


def _mass_properties(mesh: trimesh.Trimesh, parts: list[np.ndarray]) -> tuple[float, np.ndarray, np.ndarray]:
    """Volume (m³), centre of mass (m) and inertia per unit mass (m², about the COM).

    Uses the mesh itself when watertight with positive volume, else the union of its convex parts
    (overlaps counted twice, a small overestimate for CoACD parts, which barely overlap).
    """
    if mesh.is_watertight and mesh.volume > 1e-12:
        m = mesh.copy()
        if m.volume < 0:
            m.invert()
        vol = float(m.volume)
        com = np.asarray(m.center_mass, dtype=float)
        inertia = np.asarray(m.moment_inertia, dtype=float) / (m.density * vol)
        return vol, com, _sym(inertia)
    vols, coms, inertias = [], [], []
    for p in parts:
        h = trimesh.convex.convex_hull(p)
        v = float(h.volume)
        if v <= 0:
            continue
        vols.append(v)
        coms.append(np.asarray(h.center_mass))
        inertias.append(np.asarray(h.moment_inertia) / h.density)  # for density 1: I = ∫ρ..., mass = v
    if not vols:
        raise MeshError("object has no volume")
    vols_a = np.array(vols)
    total = float(vols_a.sum())
    com = (np.array(coms) * vols_a[:, None]).sum(0) / total
    inertia = np.zeros((3, 3))
    for v, c, i in zip(vols, coms, inertias):
        d = c - com
        inertia += i + v * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    return total, com, _sym(inertia / total)


def _sym(a: np.ndarray) -> np.ndarray:
    a = 0.5 * (a + a.T)
    # Guard against slightly non-physical tensors from thin scans: clamp eigenvalues.
    w, v = np.linalg.eigh(a)
    w = np.maximum(w, 1e-3 * max(w.max(), 1e-12))
    return (v * w) @ v.T
