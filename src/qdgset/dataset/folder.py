"""A dataset folder: ``catalog.sqlite``, ``grasps/<name>.h5`` and ``meshes/<name>.<ext>``.

Paths inside the folder are relative, so the folder can be moved, copied or shared as a whole.
A grasp file's ``object/file`` is the mesh path relative to the grasp file (``../meshes/<name>.obj``).

Typical use by a generator::

    with Dataset.create("out") as ds:
        rec = ds.add_mesh("mug", "/data/mug.obj", source="pybullet", mass=0.3)
        for rec in iter(lambda: ds.catalog.claim("worker-1"), None):
            grasps = search(ds.mesh_path(rec.name), ...)         # -> GraspSet
            ds.write_grasps(rec.name, grasps)                     # grasp file + catalog 'done'
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.atomic import atomic_path, copy_atomic
from qdgset.dataset.catalog import (
    CATALOG_NAME,
    Catalog,
    ObjectRecord,
    check_name,
    create_catalog,
    open_catalog,
)
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.graspfile import (
    GraspSet,
    file_sha256,
    read_grasp_file,
    write_grasp_file,
)
from qdgset.dataset.loaders import load_dataset_arrays, load_dataset_grasps

GRASPS_DIR = "grasps"
MESHES_DIR = "meshes"
VIEWS_DIR = "views"  # each object's camera views (qdgset.dataset.views)


class Dataset:
    """A dataset folder and its open catalog (a context manager; one per process)."""

    def __init__(self, root: str | os.PathLike, catalog: Catalog) -> None:
        # absolute: grasp files are written under root and then recorded relative to the catalog's
        # folder; a relative root would be joined onto that folder a second time
        self.root = Path(root).absolute()
        self.catalog = catalog

    @classmethod
    def create(cls, root: str | os.PathLike, *, exist_ok: bool = True, **catalog_kwargs: Any) -> Dataset:
        """Create a dataset folder (or open it when it exists and ``exist_ok``)."""
        root = Path(root)
        if root.exists() and not root.is_dir():
            raise DatasetError(f"{root}: exists and is not a folder")
        if (root / CATALOG_NAME).exists() and not exist_ok:
            raise DatasetError(f"{root}: a dataset already exists here")
        root.mkdir(parents=True, exist_ok=True)
        return cls(root, create_catalog(root, **catalog_kwargs))

    @classmethod
    def open(cls, root: str | os.PathLike, **catalog_kwargs: Any) -> Dataset:
        return cls(Path(root), open_catalog(root, **catalog_kwargs))

    def close(self) -> None:
        self.catalog.close()

    def __enter__(self) -> Dataset:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # --- paths --------------------------------------------------------------------------------
    def grasp_path(self, name: str) -> Path:
        """Where the grasp file of ``name`` goes (``grasps/<name>.h5``)."""
        return self.root / GRASPS_DIR / f"{check_name(name)}.h5"

    def mesh_path(self, name: str) -> Path:
        """Absolute path of the mesh of a registered object."""
        return self.catalog.absolute(self.catalog.get(name).mesh_file)

    # --- objects ------------------------------------------------------------------------------
    def add_mesh(self, name: str, mesh: Any, *, size: float | None = None, **columns: Any) -> ObjectRecord:
        """Copy a mesh into ``meshes/`` and register the object (idempotent; see Catalog.add_object).

        ``mesh`` is a mesh file (copied byte for byte, its suffix kept) or a ``trimesh.Trimesh``
        (written as ``.obj``). ``size`` (bounding-box diagonal, m, after ``scale``) is computed when
        not given. Other keyword arguments are catalog columns (``source, source_path, scale, mass,
        core_object, augmentation_index, augmentation, budget, method, protocol, seed, extra``).
        """
        check_name(name)
        meshes = self.root / MESHES_DIR
        meshes.mkdir(parents=True, exist_ok=True)
        if isinstance(mesh, (str, os.PathLike)):
            src = Path(mesh)
            if not src.is_file():
                raise DatasetError(f"{src}: no such mesh file")
            dst = meshes / f"{name}{src.suffix.lower()}"
            sha = file_sha256(src)
            if name in self.catalog:
                rec = self.catalog.get(name)
                if rec.mesh_sha256 != sha:
                    raise DatasetError(f"object {name!r} is already in {self.root} with a different mesh")
                return rec
            if not (dst.exists() and file_sha256(dst) == sha):
                copy_atomic(src, dst)
        else:
            dst = meshes / f"{name}.obj"
            if name in self.catalog:
                return self.catalog.get(name)
            with atomic_path(dst) as tmp:
                mesh.export(str(tmp), file_type="obj")
            sha = file_sha256(dst)
        if size is None:
            size = mesh_size(dst, columns.get("scale") or 1.0)
        return self.catalog.add_object(name, self.catalog.relative(dst), sha, size=size, **columns)

    def write_grasps(self, name: str, grasps: GraspSet, *, budget: int | None = None) -> ObjectRecord:
        """Write ``grasps`` as the object's grasp file (atomically) and mark it done in the catalog."""
        rec = self.catalog.get(name)
        grasps.obj.name = name
        grasps.obj.sha256 = rec.mesh_sha256
        path = write_grasp_file(self.grasp_path(name), grasps, mesh_path=self.catalog.absolute(rec.mesh_file))
        return self.catalog.mark_done(name, path, grasps=grasps, budget=budget)

    def read_grasps(self, name: str) -> GraspSet:
        rec = self.catalog.get(name)
        if rec.grasp_file is None:
            raise DatasetError(f"object {name!r} has no grasp file yet (status {rec.status})")
        return read_grasp_file(self.catalog.absolute(rec.grasp_file))

    def load(self, **filters: Any) -> dict[str, GraspSet]:
        """See :func:`qdgset.dataset.loaders.load_dataset_grasps`."""
        return load_dataset_grasps(self.root, **filters)

    def arrays(self, **filters: Any) -> dict[str, Any]:
        """See :func:`qdgset.dataset.loaders.load_dataset_arrays`."""
        return load_dataset_arrays(self.root, **filters)


def mesh_size(path: str | os.PathLike, scale: float = 1.0) -> float:
    """Bounding-box diagonal of a mesh file (m), after ``scale``."""
    import trimesh

    try:
        m = trimesh.load(str(path), force="mesh", process=False)
        b = np.asarray(m.bounds, dtype=float)
    except Exception as exc:  # trimesh raises many kinds for unreadable files
        raise DatasetError(f"{path}: cannot read mesh to measure its size ({type(exc).__name__}: {exc})") from exc
    if b.shape != (2, 3) or not np.isfinite(b).all():
        raise DatasetError(f"{path}: mesh has no finite bounds")
    return float(np.linalg.norm(b[1] - b[0]) * float(scale))
