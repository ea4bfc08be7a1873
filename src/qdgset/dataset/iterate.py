"""Reading a dataset larger than memory: an iterator over its objects or over fixed-size batches of
grasps, what a training loop needs (docs/scale.md).

Quick use::

    from qdgset.dataset import GraspStream

    stream = GraspStream("qdgset-out", label="robust", sources=["ycb"])   # filters: catalog + rows
    len(stream), stream.names[:3]              # the selected objects, in catalog order
    for obj in stream.objects():               # one object at a time
        obj.name, obj.mesh_file, obj.transforms.shape, obj.labels["quality"]
    for b in stream.batches(4096, seed=0):     # fixed-size batches across objects
        b.transforms                           # (B,4,4) T_object_gripper, object mesh frame
        b.labels["robust"], b.object_index     # (B,), index into stream.names / stream.mesh_files
        b.mesh_files[b.object_index]           # each row's mesh (absolute path)

Memory holds one object (plus one batch), whatever the size of the dataset. Only the arrays are
read (transforms, labels, descriptors and the object's mesh, scale and mass: no run record, no
genomes, no value checks; :func:`qdgset.dataset.graspfile.read_grasp_file` checks everything).
Filters: on the catalog (``sources``, ``grippers``, ``kind``, ``names``) before any file is opened,
and on the rows (``label``: keep rows where that 0/1 label is 1; ``min_quality``: measured quality
at least that, NaN fails). ``seed`` visits the objects in a seeded random order and permutes each
object's rows (no global shuffle: that would need every grasp in memory).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.dataset.catalog import open_catalog
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.graspfile import file_sha256, read_grasp_arrays
from qdgset.dataset.parallel import ordered_map

#: Labels ``label=`` may filter on (0/1 labels).
FILTER_LABELS = ("valid", "touched", "success", "robust")
#: Bytes per grasp of :func:`qdgset.dataset.loaders.load_dataset_arrays`'s output (transforms 128,
#: descriptors 24, object_index 8, six labels 13, dr_holds and dr_trials 8).
BYTES_PER_GRASP = 128 + 24 + 8 + 13 + 8


@dataclass
class ObjectArrays:
    """One object's grasps as the iterator yields them (rows already filtered)."""

    index: int  # position in the stream's objects (catalog order)
    name: str
    source: str
    mesh_file: Path  # absolute path of the mesh the transforms refer to
    scale: float
    mass: float  # kg, NaN where unknown
    transforms: np.ndarray  # (n,4,4) T_object_gripper, object mesh frame, metres
    descriptors: np.ndarray  # (n,3) wrist position, object frame, metres
    labels: dict[str, np.ndarray]  # (n,) each

    def __len__(self) -> int:
        return int(self.transforms.shape[0])


@dataclass
class GraspBatch:
    """A batch of grasps from one or more objects."""

    transforms: np.ndarray  # (B,4,4)
    descriptors: np.ndarray  # (B,3)
    labels: dict[str, np.ndarray]  # (B,) each
    object_index: np.ndarray  # (B,) int64, index into GraspStream.names / mesh_files

    def __len__(self) -> int:
        return int(self.transforms.shape[0])


def _read_one(task: tuple) -> dict[str, Any]:
    """Read (and filter) one object's arrays; runs in a worker where ``workers`` > 1."""
    path, sha, label, min_quality, seed = task
    if sha is not None and file_sha256(path) != sha:
        raise DatasetError(f"{path} does not match its catalog checksum")
    a = read_grasp_arrays(path)
    keep = None
    if label is not None:
        keep = a["labels"][label] == 1
    if min_quality is not None:
        q = np.nan_to_num(a["labels"]["quality"], nan=-1.0) >= min_quality
        keep = q if keep is None else keep & q
    if seed is not None:
        rows = np.random.default_rng(seed).permutation(len(a["transforms"]))
        rows = rows[keep[rows]] if keep is not None else rows
    else:
        rows = np.flatnonzero(keep) if keep is not None else None
    if rows is not None:
        a["transforms"], a["descriptors"] = a["transforms"][rows], a["descriptors"][rows]
        a["labels"] = {k: v[rows] for k, v in a["labels"].items()}
    return a


class GraspStream:
    """The grasps of a dataset's done objects, streamed (see the module docstring)."""

    def __init__(
        self,
        dataset: str | os.PathLike,
        *,
        label: str | None = None,
        min_quality: float | None = None,
        sources: str | Sequence[str] | None = None,
        grippers: str | Sequence[str] | None = None,
        kind: str | None = None,
        names: Sequence[str] | None = None,
        verify: bool = False,
        workers: int = 1,
    ) -> None:
        if label is not None and label not in FILTER_LABELS:
            raise DatasetError(f"label must be one of {', '.join(FILTER_LABELS)}, not {label!r}")
        if min_quality is not None and not 0.0 <= min_quality <= 1.0:
            raise DatasetError(f"min_quality must lie in [0, 1], got {min_quality}")
        self.root = Path(dataset)
        self.label, self.min_quality, self.verify, self.workers = label, min_quality, verify, max(1, int(workers))
        rows = []
        with open_catalog(self.root) as cat:
            for rec in cat.iter_objects(status="done", source=sources, gripper=grippers, kind=kind, names=names):
                if rec.grasp_file is None:
                    raise DatasetError(f"object {rec.name!r} is done but has no grasp file in the catalog")
                rows.append((rec.name, rec.source, cat.absolute(rec.grasp_file), cat.absolute(rec.mesh_file),
                             rec.grasp_sha256, rec.grasps or 0, rec.successes or 0))
        self.names = np.array([r[0] for r in rows], dtype=object)
        self.sources = np.array([r[1] for r in rows], dtype=object)
        self.grasp_files = [r[2] for r in rows]
        #: each object's mesh as the catalog records it (absolute; ObjectArrays.mesh_file is the grasp file's)
        self.mesh_files = np.array([str(r[3]) for r in rows], dtype=object)
        self._sha = [r[4] for r in rows]
        #: grasps per object (catalog counts, before the row filters)
        self.counts = np.array([r[5] for r in rows], dtype=np.int64)
        self.successes = np.array([r[6] for r in rows], dtype=np.int64)

    def __len__(self) -> int:
        return len(self.names)

    @property
    def grasps(self) -> int:
        """Grasps of the selected objects before the row filters (catalog counts)."""
        return int(self.counts.sum())

    def objects(self, *, seed: int | None = None) -> Iterator[ObjectArrays]:
        """Each selected object's (filtered) grasps, in catalog order or, with ``seed``, shuffled."""
        order = np.arange(len(self)) if seed is None else np.random.default_rng(seed).permutation(len(self))
        tasks = ((str(self.grasp_files[i]), self._sha[i] if self.verify else None, self.label, self.min_quality,
                  None if seed is None else [seed, int(i)]) for i in order)
        for i, a in zip(order, ordered_map(_read_one, tasks, self.workers)):
            yield ObjectArrays(index=int(i), name=str(self.names[i]), source=str(self.sources[i]),
                               mesh_file=a["mesh_file"], scale=a["scale"], mass=a["mass"],
                               transforms=a["transforms"], descriptors=a["descriptors"], labels=a["labels"])

    def batches(self, size: int, *, seed: int | None = None, drop_last: bool = False) -> Iterator[GraspBatch]:
        """Batches of ``size`` grasps (the last one smaller unless ``drop_last``); labels are those
        every object read so far carries (the six labels always)."""
        if int(size) < 1:
            raise DatasetError(f"batch size must be at least 1, got {size}")
        size = int(size)
        buf: list[ObjectArrays] = []
        held = 0
        for obj in self.objects(seed=seed):
            if not len(obj):
                continue
            buf.append(obj)
            held += len(obj)
            while held >= size:
                batch, buf = _take(buf, size)
                held -= size
                yield batch
        if held and not drop_last:
            yield _take(buf, held)[0]


def _take(buf: list[ObjectArrays], n: int) -> tuple[GraspBatch, list[ObjectArrays]]:
    """The first ``n`` rows of the buffered objects as a batch, and what is left of them."""
    parts, rest, need = [], [], n
    for o in buf:
        if need == 0:
            rest.append(o)
            continue
        k = min(need, len(o))
        parts.append((o, slice(0, k)))
        if k < len(o):
            rest.append(ObjectArrays(o.index, o.name, o.source, o.mesh_file, o.scale, o.mass, o.transforms[k:],
                                     o.descriptors[k:], {key: v[k:] for key, v in o.labels.items()}))
        need -= k
    keys = [k for k in parts[0][0].labels if all(k in o.labels for o, _ in parts)]
    batch = GraspBatch(
        transforms=np.concatenate([o.transforms[s] for o, s in parts]),
        descriptors=np.concatenate([o.descriptors[s] for o, s in parts]),
        labels={k: np.concatenate([o.labels[k][s] for o, s in parts]) for k in keys},
        object_index=np.concatenate([np.full(s.stop - s.start, o.index, np.int64) for o, s in parts]),
    )
    return batch, rest


def iter_objects(dataset: str | os.PathLike, **kwargs: Any) -> Iterator[ObjectArrays]:
    """``GraspStream(dataset, **filters).objects()`` (``seed=`` goes to :meth:`GraspStream.objects`)."""
    seed = kwargs.pop("seed", None)
    return GraspStream(dataset, **kwargs).objects(seed=seed)


def iter_batches(dataset: str | os.PathLike, batch_size: int, **kwargs: Any) -> Iterator[GraspBatch]:
    """``GraspStream(dataset, **filters).batches(batch_size)`` (``seed=``, ``drop_last=`` go to the batches)."""
    seed, drop_last = kwargs.pop("seed", None), kwargs.pop("drop_last", False)
    return GraspStream(dataset, **kwargs).batches(batch_size, seed=seed, drop_last=drop_last)
