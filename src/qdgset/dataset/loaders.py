"""Read a whole dataset for training: every done object's grasps, as GraspSets or flat arrays.

:func:`load_dataset_grasps` (``{name: GraspSet}``, filtered by source, kind, names, successes
only, checksums verified on request) and :func:`load_dataset_arrays` (one array per key over all
objects, the layout a training loop wants). Both read the catalog (:mod:`qdgset.dataset.catalog`)
and the grasp files (:mod:`qdgset.dataset.graspfile`); they write nothing.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from qdgset.dataset.catalog import open_catalog
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.graspfile import file_sha256, read_grasp_file
from qdgset.dataset.grasps import LABEL_DTYPES, GraspSet


def load_dataset_grasps(
    dataset_dir: str | os.PathLike,
    *,
    names: Sequence[str] | None = None,
    source: str | Sequence[str] | None = None,
    kind: str | None = None,
    success_only: bool = False,
    verify: bool = False,
) -> dict[str, GraspSet]:
    """The grasps of every done object of a dataset, ``{name: GraspSet}`` in catalog order.

    ``success_only`` keeps the success archive (rows with success = 1); ``verify`` checks each
    grasp file's sha256 against the catalog.
    """
    out: dict[str, GraspSet] = {}
    with open_catalog(dataset_dir) as cat:
        for rec in cat.objects(status="done", source=source, kind=kind, names=names):
            if rec.grasp_file is None:
                raise DatasetError(f"object {rec.name!r} is done but has no grasp file in the catalog")
            path = cat.absolute(rec.grasp_file)
            if verify and file_sha256(path) != rec.grasp_sha256:
                raise DatasetError(f"object {rec.name!r}: {path} does not match its catalog checksum")
            g = read_grasp_file(path)
            out[rec.name] = g.success_archive() if success_only else g
    return out


def load_dataset_arrays(dataset_dir: str | os.PathLike, **kwargs: Any) -> dict[str, Any]:
    """A dataset's grasps as flat numpy arrays, ready for training (same filters as load_dataset_grasps).

    Returns ``transforms`` (M,4,4), ``object_index`` (M,) into ``names``, every label present in
    all objects (``valid``, ``success``, ``robust``, ``quality``, ...) as (M,), ``descriptors``
    (M,3), and per object (K,): ``names``, ``mesh_files`` (absolute paths), ``scales``, ``masses``.
    """
    sets = load_dataset_grasps(dataset_dir, **kwargs)
    names = list(sets)
    gs = [sets[n] for n in names]
    label_keys = [k for k in (gs[0].labels if gs else {}) if all(k in g.labels for g in gs)]
    out: dict[str, Any] = {
        "names": np.array(names, dtype=object),
        "transforms": np.concatenate([g.transforms for g in gs]) if gs else np.zeros((0, 4, 4)),
        "object_index": np.concatenate([np.full(len(g), i, np.int64) for i, g in enumerate(gs)]) if gs else np.zeros(0, np.int64),
        "descriptors": np.concatenate([g.descriptors for g in gs]) if gs else np.zeros((0, 3)),
        "mesh_files": np.array([str(g.mesh_path()) for g in gs], dtype=object),
        "scales": np.array([g.obj.scale for g in gs], dtype=float),
        "masses": np.array([g.obj.mass for g in gs], dtype=float),
    }
    for k in label_keys or ("valid", "touched", "success", "fitness", "robust", "quality"):
        out[k] = np.concatenate([g.labels[k] for g in gs]) if gs else np.zeros(0, LABEL_DTYPES[k])
    return out
