"""Grasps in memory: :class:`GraspSet` (poses, labels, descriptors, genomes, object, run) and its
:class:`ObjectInfo`, with the label keys and types every grasp file carries (docs/file-format.md).

Reading and writing them as HDF5 files is :mod:`qdgset.dataset.graspfile`; this module does no I/O.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.dataset.errors import DatasetError

#: The six labels every qdgset grasp file carries.
LABEL_KEYS = ("valid", "touched", "success", "fitness", "robust", "quality")
#: Labels a file may carry in addition.
OPTIONAL_LABEL_KEYS = ("dr_holds", "dr_trials", "hold_estimate", "hold_lower")
LABEL_DTYPES: dict[str, np.dtype] = {
    "valid": np.dtype(np.int8),
    "touched": np.dtype(np.int8),
    "success": np.dtype(np.int8),
    "fitness": np.dtype(np.int8),
    "robust": np.dtype(np.int8),
    "quality": np.dtype(np.float64),
    "dr_holds": np.dtype(np.int32),
    "dr_trials": np.dtype(np.int32),
    "hold_estimate": np.dtype(np.float64),
    "hold_lower": np.dtype(np.float64),
}
#: Default ``gripper/configuration``: the Panda's full opening width (m).
DEFAULT_GRIPPER_CONFIGURATION = 0.08

#: The float fields of ``object/`` (NaN where unknown).
OBJECT_FLOATS = ("scale", "mass", "density", "friction")


@dataclass
class ObjectInfo:
    """The ``object/`` group: which mesh the grasps belong to and its rigid-body properties.

    ``file`` is the mesh path relative to the grasp file's folder (``/`` separators). Unknown
    quantities are NaN.
    """

    file: str
    scale: float = 1.0
    mass: float = float("nan")
    com: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    density: float = float("nan")
    friction: float = float("nan")
    name: str | None = None
    sha256: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.file = str(self.file).replace(os.sep, "/")
        for key in OBJECT_FLOATS:
            v = getattr(self, key)
            setattr(self, key, float("nan") if v is None else float(v))
        com = np.full(3, np.nan) if self.com is None else np.asarray(self.com, dtype=np.float64).reshape(-1)
        if com.shape != (3,):
            raise ValueError(f"object com must have 3 components, got shape {com.shape}")
        self.com = com

    @classmethod
    def from_prepared(cls, obj: Any, file: str, *, sha256: str | None = None, name: str | None = None) -> "ObjectInfo":
        """The ``object/`` group of a :class:`qdgset.objects.prepare.PreparedObject` (kg, kg/m³, its
        centre of mass in the mesh frame) whose mesh is ``file``; ``sha256`` of that file's bytes."""
        return cls(file=file, mass=obj.mass, com=obj.com, density=obj.density, friction=obj.friction,
                   name=obj.name if name is None else name, sha256=sha256)


def _as_label(key: str, value: Any, n: int) -> np.ndarray:
    a = np.asarray(value)
    if a.ndim == 0:
        a = np.full(n, a)
    a = a.reshape(-1) if a.ndim == 1 else a
    if a.shape != (n,):
        raise ValueError(f"label {key!r} has shape {a.shape}, expected ({n},)")
    dt = LABEL_DTYPES.get(key)
    if dt is None:
        return a
    if dt.kind == "f":
        return a.astype(dt)
    if a.dtype.kind == "f":
        if np.isnan(a).any():
            raise ValueError(f"label {key!r} contains NaN; only 'quality' may be unmeasured")
    return a.astype(dt)


#: The per-grasp joint vectors of a hand's grasp file (``grasps/hand/<key>``, (N, J) rad).
HAND_QPOS_KEYS = ("pregrasp_qpos", "grasp_qpos", "squeeze_qpos")


def _hand_block(h: Mapping, n: int) -> dict[str, Any]:
    """A checked copy of a hand block (see :attr:`GraspSet.hand`); ValueError on wrong shapes."""
    names = tuple(str(x) for x in h["joint_names"])
    out: dict[str, Any] = {"joint_names": names, "synergy_names": tuple(str(x) for x in h["synergy_names"])}
    syn = np.asarray(h["synergy"]).reshape(-1)
    if len(syn) != n:
        raise ValueError(f"hand synergy must have shape ({n},), got {syn.shape}")
    if n and (syn.min() < 0 or syn.max() >= len(out["synergy_names"])):
        raise ValueError(f"hand synergy indices must lie in 0..{len(out['synergy_names']) - 1}")
    out["synergy"] = syn.astype(np.int16)
    for k in HAND_QPOS_KEYS:
        q = np.asarray(h[k], dtype=np.float64)
        if q.shape != (n, len(names)):
            raise ValueError(f"hand {k} must have shape ({n}, {len(names)}), got {q.shape}")
        out[k] = q
    if h.get("rest_transforms") is not None:  # optional: files written before it lack it
        T = np.asarray(h["rest_transforms"], dtype=np.float64)
        if T.shape != (n, 4, 4):
            raise ValueError(f"hand rest_transforms must have shape ({n}, 4, 4), got {T.shape}")
        out["rest_transforms"] = T
    return out


@dataclass
class GraspSet:
    """The grasps of one object with their labels, descriptors and provenance (one grasp file).

    ``labels`` holds :data:`LABEL_KEYS` (required) and optionally :data:`OPTIONAL_LABEL_KEYS`, each
    (N,). ``descriptors`` defaults to the wrist positions ``transforms[:, :3, 3]``. ``run`` holds the
    ``run/`` attributes. ``extra_qualities`` maps a path under ``grasps/qualities/`` (for example
    ``"acronym/object_in_gripper"``) to an (N,) array. ``path`` is where the set was last read from
    or written to (not stored).
    """

    transforms: np.ndarray
    labels: dict[str, np.ndarray]
    obj: ObjectInfo
    run: dict[str, Any] = field(default_factory=dict)
    descriptors: np.ndarray | None = None
    genomes: np.ndarray | None = None
    gripper_type: str = "panda"
    gripper_configuration: Any = DEFAULT_GRIPPER_CONFIGURATION
    extra_qualities: dict[str, np.ndarray] = field(default_factory=dict)
    path: Path | None = field(default=None, compare=False, repr=False)
    #: a multi-finger hand's per-grasp data (docs/file-format.md, "Hands"): ``synergy`` (N,) int,
    #: ``pregrasp_qpos``, ``grasp_qpos``, ``squeeze_qpos`` (N, J) rad, ``joint_names`` (J,) and
    #: ``synergy_names``; None for a parallel-jaw gripper (nothing is written)
    hand: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.transforms, dtype=np.float64)
        if t.ndim == 2 and t.shape == (4, 4):
            t = t[None]
        if t.ndim != 3 or t.shape[1:] != (4, 4):
            raise ValueError(f"transforms must have shape (N,4,4), got {t.shape}")
        self.transforms = t
        n = t.shape[0]
        labels = dict(self.labels)
        missing = [k for k in LABEL_KEYS if k not in labels]
        if missing:
            raise ValueError(f"missing labels {missing}; a grasp set needs {list(LABEL_KEYS)}")
        self.labels = {k: _as_label(k, v, n) for k, v in labels.items()}
        if self.descriptors is None:
            d = t[:, :3, 3].copy()
        else:
            d = np.asarray(self.descriptors, dtype=np.float64)
        if d.ndim != 2 or d.shape[0] != n:
            raise ValueError(f"descriptors must have shape ({n}, D), got {d.shape}")
        self.descriptors = d
        if self.genomes is not None:
            g = np.asarray(self.genomes, dtype=np.float64)
            if g.ndim != 2 or g.shape[0] != n:
                raise ValueError(f"genomes must have shape ({n}, G), got {g.shape}")
            self.genomes = g
        self.extra_qualities = {k.strip("/"): _as_label(k, v, n) for k, v in self.extra_qualities.items()}
        if self.hand is not None:
            self.hand = _hand_block(self.hand, n)
        if not isinstance(self.obj, ObjectInfo):
            self.obj = ObjectInfo(**dict(self.obj))
        self.run = dict(self.run)

    # --- construction -------------------------------------------------------------------------
    @classmethod
    def from_result(
        cls,
        transforms: np.ndarray,
        result: Any,
        *,
        obj: ObjectInfo | Mapping,
        run: Mapping | None = None,
        descriptors: np.ndarray | None = None,
        genomes: np.ndarray | None = None,
        **kwargs: Any,
    ) -> GraspSet:
        """A set from an evaluation result: a mapping or an object with label attributes/arrays."""
        return cls(
            transforms=transforms,
            labels=labels_from(result),
            obj=obj if isinstance(obj, ObjectInfo) else ObjectInfo(**dict(obj)),
            run=dict(run or {}),
            descriptors=descriptors,
            genomes=genomes,
            **kwargs,
        )

    # --- views --------------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.transforms.shape[0])

    @property
    def n(self) -> int:
        return len(self)

    def label(self, key: str) -> np.ndarray:
        return self.labels[key]

    @property
    def success(self) -> np.ndarray:
        return self.labels["success"].astype(bool)

    @property
    def robust(self) -> np.ndarray:
        return self.labels["robust"].astype(bool)

    @property
    def quality(self) -> np.ndarray:
        return self.labels["quality"]

    def counts(self) -> dict[str, int]:
        """``grasps``, ``valid``, ``successes`` and ``robust`` counts."""
        return {
            "grasps": len(self),
            "valid": int(self.labels["valid"].astype(bool).sum()),
            "successes": int(self.success.sum()),
            "robust": int(self.robust.sum()),
        }

    def mesh_path(self) -> Path:
        """Absolute path of the mesh (``object/file`` resolved against the grasp file's folder)."""
        p = Path(self.obj.file)
        if p.is_absolute():
            return p
        if self.path is None:
            raise DatasetError(f"mesh {self.obj.file!r} is relative and this grasp set has no file path")
        return (Path(self.path).resolve().parent / p).resolve()

    # --- row operations -----------------------------------------------------------------------
    def select(self, rows: np.ndarray | Sequence[int] | Sequence[bool]) -> GraspSet:
        """A new set with the given rows (boolean mask of length N or integer indices)."""
        idx = np.asarray(rows)
        if idx.dtype == bool:
            if idx.shape != (len(self),):
                raise ValueError(f"mask has shape {idx.shape}, expected ({len(self)},)")
            idx = np.flatnonzero(idx)
        idx = idx.astype(np.int64).reshape(-1)
        return replace(
            self,
            transforms=self.transforms[idx],
            labels={k: v[idx] for k, v in self.labels.items()},
            descriptors=self.descriptors[idx],
            genomes=None if self.genomes is None else self.genomes[idx],
            extra_qualities={k: v[idx] for k, v in self.extra_qualities.items()},
            obj=replace(self.obj, com=self.obj.com.copy(), extra=dict(self.obj.extra)),
            run=dict(self.run),
            hand=None if self.hand is None else {k: (v[idx] if isinstance(v, np.ndarray) else v) for k, v in self.hand.items()},
        )

    def success_archive(self) -> GraspSet:
        """The rows with ``success`` = 1 (the QD search's output, docs/method.md)."""
        return self.select(self.success)

    def robust_only(self) -> GraspSet:
        return self.select(self.robust)

    def copy(self) -> GraspSet:
        return self.select(np.arange(len(self)))

    @classmethod
    def concatenate(cls, sets: Sequence[GraspSet], *, run: Mapping | None = None) -> GraspSet:
        """Stack sets of the same object (the first set's object, gripper and, unless given, run).

        Labels, extra qualities and genomes are kept where every set has them (genomes also need
        the same width); evaluation counts of ``run`` are summed when ``run`` is not given.
        """
        sets = list(sets)
        if not sets:
            raise ValueError("concatenate needs at least one grasp set")
        first = sets[0]
        for s in sets[1:]:
            if s.obj.sha256 and first.obj.sha256 and s.obj.sha256 != first.obj.sha256:
                raise DatasetError(
                    f"cannot concatenate grasps of different meshes ({first.obj.file} and {s.obj.file})"
                )
        label_keys = [k for k in first.labels if all(k in s.labels for s in sets)]
        extra_keys = [k for k in first.extra_qualities if all(k in s.extra_qualities for s in sets)]
        genomes = None
        if all(s.genomes is not None for s in sets) and len({s.genomes.shape[1] for s in sets}) == 1:
            genomes = np.concatenate([s.genomes for s in sets])
        if run is None:
            merged = dict(first.run)
            for key in ("evaluations_total", "evaluations_valid_first", "elapsed_s"):
                vals = [s.run.get(key) for s in sets]
                if all(v is not None for v in vals):
                    merged[key] = sum(vals)
        else:
            merged = dict(run)
        dims = {s.descriptors.shape[1] for s in sets}
        return replace(
            first,
            transforms=np.concatenate([s.transforms for s in sets]),
            labels={k: np.concatenate([s.labels[k] for s in sets]) for k in label_keys},
            descriptors=np.concatenate([s.descriptors for s in sets]) if len(dims) == 1 else None,
            genomes=genomes,
            extra_qualities={k: np.concatenate([s.extra_qualities[k] for s in sets]) for k in extra_keys},
            obj=replace(first.obj, com=first.obj.com.copy(), extra=dict(first.obj.extra)),
            run=merged,
        )

    # --- checks -------------------------------------------------------------------------------
    def check(self, *, name: str | None = None, atol: float = 1e-4) -> None:
        """Check values (finite rigid transforms, label ranges and implications); raise DatasetError.

        Implications: robust ⇒ success ⇒ touched ⇒ valid, fitness ∈ {0,1,2}, robust ⇒ fitness = 2,
        quality, hold_estimate, hold_lower ∈ [0, 1] or NaN, dr_holds ≤ dr_trials.
        """
        where = name or (str(self.path) if self.path else "grasp set")

        def fail(msg: str) -> None:
            raise DatasetError(f"{where}: {msg}")

        t = self.transforms
        if not np.isfinite(t).all():
            fail("grasps/transforms contains non-finite values")
        if len(self):
            if np.abs(t[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max() > atol:
                fail("grasps/transforms are not homogeneous (last row must be 0 0 0 1)")
            r = t[:, :3, :3]
            err = np.abs(np.einsum("nji,njk->nik", r, r) - np.eye(3)).max(axis=(1, 2))
            bad = np.flatnonzero(err > atol)
            if bad.size:
                fail(f"grasps/transforms row {bad[0]} is not a rotation (R^T R - I up to {err[bad[0]]:.2g})")
            # rows orthonormal (checked above): det R is the triple product r0 . (r1 x r2), +-1
            det = np.einsum("ni,ni->n", r[:, 0], np.cross(r[:, 1], r[:, 2]))
            bad = np.flatnonzero(det < 0)
            if bad.size:
                fail(f"grasps/transforms row {bad[0]} is a reflection (det R < 0)")
        lab = self.labels
        for key in ("valid", "touched", "success", "robust"):
            a = lab[key]
            if not ((a == 0) | (a == 1)).all():
                fail(f"label {key} must be 0 or 1")
        f = lab["fitness"]
        if not ((f >= 0) & (f <= 2)).all():  # int8: 0, 1 or 2
            fail("label fitness must be 0, 1 or 2")
        for hi, lo in (("robust", "success"), ("success", "touched"), ("touched", "valid")):
            bad = np.flatnonzero((lab[hi] == 1) & (lab[lo] == 0))
            if bad.size:
                fail(f"row {bad[0]} has {hi}=1 but {lo}=0")
        bad = np.flatnonzero((lab["robust"] == 1) & (lab["fitness"] != 2))
        if bad.size:
            fail(f"row {bad[0]} is robust but its fitness is {lab['fitness'][bad[0]]}, not 2")
        q = lab["quality"]
        if ((q < 0) | (q > 1)).any():
            fail("label quality must lie in [0, 1] (NaN where not measured)")
        for key in ("hold_estimate", "hold_lower"):
            if key in lab and ((lab[key] < 0) | (lab[key] > 1)).any():
                fail(f"label {key} must lie in [0, 1] (NaN where not measured)")
        if "dr_holds" in lab and "dr_trials" in lab:
            if (lab["dr_holds"] > lab["dr_trials"]).any() or (lab["dr_holds"] < 0).any():
                fail("dr_holds must lie in [0, dr_trials]")
        if not np.isfinite(self.descriptors).all():
            fail("grasps/descriptors contains non-finite values")
        if not self.obj.file:
            fail("object/file is empty")


def labels_from(result: Any) -> dict[str, np.ndarray]:
    """Label arrays from a mapping or an object with attributes ``valid, touched, ... dr_trials``."""
    out: dict[str, np.ndarray] = {}
    for key in LABEL_KEYS + OPTIONAL_LABEL_KEYS:
        if isinstance(result, Mapping):
            v = result.get(key)
        else:
            v = getattr(result, key, None)
        if v is not None:
            out[key] = np.asarray(v)
    missing = [k for k in LABEL_KEYS if k not in out]
    if missing:
        raise ValueError(f"evaluation result lacks labels {missing}")
    return out


def empty_grasp_set(obj: ObjectInfo | Mapping, *, run: Mapping | None = None, genome_dim: int | None = None) -> GraspSet:
    """A set with no grasps (an object whose search found nothing still gets a file)."""
    return GraspSet(
        transforms=np.zeros((0, 4, 4)),
        labels={k: np.zeros(0, LABEL_DTYPES[k]) for k in LABEL_KEYS},
        obj=obj if isinstance(obj, ObjectInfo) else ObjectInfo(**dict(obj)),
        run=dict(run or {}),
        genomes=None if genome_dim is None else np.zeros((0, genome_dim)),
    )
