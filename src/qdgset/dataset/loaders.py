"""Read a whole dataset for training: every done object's grasps, as GraspSets or flat arrays.

:func:`load_dataset_grasps` (``{name: GraspSet}``, filtered by source, kind, names, successes
only, checksums verified on request) and :func:`load_dataset_arrays` (one array per key over all
objects, the layout a training loop wants). Both read the catalog (:mod:`qdgset.dataset.catalog`)
and the grasp files (:mod:`qdgset.dataset.graspfile`); they write nothing. Both hold the whole
selection in memory; a dataset larger than memory is read with :mod:`qdgset.dataset.iterate`.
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
from qdgset.dataset.iterate import BYTES_PER_GRASP, GraspStream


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


#: What :func:`load_dataset_arrays` loads at most unless told otherwise (bytes of its output).
DEFAULT_MAX_LOAD_BYTES = 4 << 30


def _human(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1000
    return f"{n:.1f} TB"


def load_dataset_arrays(dataset_dir: str | os.PathLike, *, max_bytes: int | None = DEFAULT_MAX_LOAD_BYTES,
                        **kwargs: Any) -> dict[str, Any]:
    """A dataset's grasps as flat numpy arrays, ready for training (same filters as load_dataset_grasps).

    Returns ``transforms`` (M,4,4), ``object_index`` (M,) into ``names``, every label present in
    all objects (``valid``, ``success``, ``robust``, ``quality``, ...) as (M,), ``descriptors``
    (M,3), and per object (K,): ``names``, ``mesh_files`` (absolute paths), ``scales``, ``masses``.

    Everything is held in memory: about 180 bytes per grasp (``BYTES_PER_GRASP``), 11 GB for
    QDGset's 62 million grasps. Before reading any grasp file the catalog's counts give the size;
    above ``max_bytes`` (default 4 GiB; None: no limit) this raises a DatasetError saying how much
    it would load. Datasets that large are read with :class:`qdgset.dataset.iterate.GraspStream`,
    one object or one fixed-size batch at a time (docs/scale.md).
    """
    success_only = bool(kwargs.pop("success_only", False))
    verify = bool(kwargs.pop("verify", False))
    names, source, kind = kwargs.pop("names", None), kwargs.pop("source", None), kwargs.pop("kind", None)
    if kwargs:
        raise TypeError(f"load_dataset_arrays: unknown arguments {sorted(kwargs)}")
    stream = GraspStream(dataset_dir, label="success" if success_only else None, sources=source, kind=kind,
                         names=names, verify=verify)
    expected = int((stream.successes if success_only else stream.counts).sum())
    size = expected * BYTES_PER_GRASP
    if max_bytes is not None and size > max_bytes:
        raise DatasetError(
            f"load_dataset_arrays would load {expected:,} grasps of {len(stream):,} objects ({_human(size)}) from "
            f"{dataset_dir}, above max_bytes={_human(max_bytes)}; read it in batches with "
            "qdgset.dataset.GraspStream(dataset).batches(N), or pass a larger max_bytes (None: no limit)"
        )
    return _fill(stream, expected)


def _fill(stream: Any, expected: int) -> dict[str, Any]:
    """The flat arrays of every object of ``stream``, filled in place (preallocated from the
    catalog's counts; grown where a file holds more rows than its catalog row says)."""
    out: dict[str, Any] = {"names": np.array(list(stream.names), dtype=object)}
    cap = max(expected, 0)
    arrays: dict[str, np.ndarray] = {
        "transforms": np.empty((cap, 4, 4)), "object_index": np.empty(cap, np.int64), "descriptors": np.empty((cap, 3)),
    }
    labels: dict[str, np.ndarray] | None = None
    mesh_files, scales, masses = [], [], []
    n = 0
    for obj in stream.objects():
        k = len(obj)
        if labels is None:
            labels = {key: np.empty(cap, v.dtype) for key, v in obj.labels.items()}
        else:  # a label not every object carries is left out
            labels = {key: v for key, v in labels.items() if key in obj.labels}
        if n + k > len(arrays["transforms"]):
            grow = max(n + k, 2 * len(arrays["transforms"]))
            arrays = {key: _grown(v, grow) for key, v in arrays.items()}
            labels = {key: _grown(v, grow) for key, v in labels.items()}
        arrays["transforms"][n:n + k] = obj.transforms
        arrays["descriptors"][n:n + k] = obj.descriptors
        arrays["object_index"][n:n + k] = obj.index
        for key, v in labels.items():
            v[n:n + k] = obj.labels[key]
        mesh_files.append(str(obj.mesh_file))
        scales.append(obj.scale)
        masses.append(obj.mass)
        n += k
    out.update({key: v[:n] if len(v) != n else v for key, v in arrays.items()})
    out["mesh_files"] = np.array(mesh_files, dtype=object)
    out["scales"] = np.array(scales, dtype=float)
    out["masses"] = np.array(masses, dtype=float)
    if labels is None:
        labels = {k: np.zeros(0, LABEL_DTYPES[k]) for k in ("valid", "touched", "success", "fitness", "robust", "quality")}
    for key, v in labels.items():
        out[key] = v[:n] if len(v) != n else v
    return out


def _grown(a: np.ndarray, rows: int) -> np.ndarray:
    b = np.empty((rows,) + a.shape[1:], a.dtype)
    b[: len(a)] = a
    return b
