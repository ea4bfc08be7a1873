"""One object's task in ``qdgset generate``: what a worker needs to search a core object or bootstrap
an augmented one, as typed, frozen values (docs/catalog.md, "The task column").

:class:`TaskSettings` are the job's settings as they apply to one object (its own seed, budget,
method, protocol, re-trials, ...). They are built once from the :class:`GenerateConfig` when the
object is registered and stored in the catalog's ``task_json`` column with their version
(:data:`TASK_VERSION`); the driver reads them back into the same type, so a setting is added in one
place: a field here with its default. Catalogs written before the column existed keep working: their
rows' ``extra_json`` held the same settings under the keys of :data:`LEGACY_KEYS`.

:class:`ObjectTask` is what the driver hands to a worker: the row's identity and files, its
settings, and for an augmented object its core's finished grasp file and the deformation.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.dataset.schema import ObjectRecord
from qdgset.pipeline.config import GenerateConfig

#: Version of the stored settings (``task_version`` in ``task_json``).
TASK_VERSION = 1
#: Settings a row's ``extra_json`` held before ``task_json`` existed (field name -> extra key).
LEGACY_KEYS = {
    "robust_k": "dr_trials", "final_dr": "quality_trials", "batch_size": "batch_size", "keep": "keep",
    "density": "density", "friction": "friction", "transfer_threshold": "transfer_threshold",
    "settings_hash": "settings_hash", "gripper": "gripper",
}


@dataclass(frozen=True)
class TaskSettings:
    """The job's settings for one object (units: trials, kg/m³; docs/cli.md, ``generate``)."""

    method: str  # resolved search method name (never "default")
    protocol: str  # as configured; the worker resolves it (the file records NAME@VERSION)
    budget: int  # simulated trials: a core object's search budget; an augmentation's budget, transfer included,
    # for a variant that searches on (+search), else the trials searched on after the transfer (continue_budget)
    seed: int  # the object's own seed (qdgset.pipeline.registration.object_seed)
    robust_k: int = 3  # re-trials a success must all hold to be robust (config dr_trials)
    final_dr: int = 0  # re-trials of every success-archive elite at the end (config quality_trials)
    batch_size: int = 500
    keep: str = "archive+negatives"
    density: float | None = None  # kg/m³, used where the object has no mass
    friction: float = 1.0
    transfer_threshold: int = 500  # successful transferred grasps an augmentation should keep
    settings_hash: str = ""  # GenerateConfig.settings_hash(): checked when a file is reused
    gripper: str | None = None  # None: the Panda
    observations: dict | None = None  # camera views to render (ViewSettings.to_dict()); None: none
    prior: str | None = None  # a grasp model file: the learned bootstrap of a core object's search
    prior_sha256: str | None = None  # its content when the job was configured (checked by the worker)
    prior_candidates: int = 20_000
    prior_filter: int = 0  # with a prior: the model picks the best 1/N of N x the offspring (0: no filter)
    transfer_variant: str | None = None  # an augmentation's (qdgset.pipeline.bootstrap); None: "paper" (older rows), cores

    @classmethod
    def from_config(cls, cfg: GenerateConfig, *, method: str, seed: int, core: bool,
                    gripper: str | None = None) -> "TaskSettings":
        """The settings of one object of ``cfg`` (``gripper``: the object's source's own, else the job's)."""
        g = gripper or (None if cfg.gripper == "panda" else cfg.gripper)
        views = cfg.view_settings()
        return cls(method=method, protocol=cfg.protocol, budget=int(cfg.budget if core else cfg.augmentation_budget),
                   seed=int(seed), robust_k=int(cfg.dr_trials), final_dr=int(cfg.quality_trials),
                   batch_size=int(cfg.batch_size), keep=cfg.keep, density=cfg.density, friction=float(cfg.friction),
                   transfer_threshold=int(cfg.threshold), settings_hash=cfg.settings_hash(), gripper=g,
                   observations=None if views is None else views.to_dict(),
                   prior=cfg.prior if core else None,
                   prior_sha256=cfg.prior_sha256 if core else None, prior_candidates=int(cfg.prior_candidates),
                   prior_filter=int(cfg.prior_filter) if core and cfg.prior else 0,
                   transfer_variant=None if core else cfg.transfer_variant)

    def to_json(self) -> str:
        return json.dumps({"task_version": TASK_VERSION, **asdict(self)}, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "TaskSettings":
        d = json.loads(text)
        version = int(d.pop("task_version", 0))
        if version > TASK_VERSION:
            raise ValueError(f"task settings of version {version} are newer than this qdgset ({TASK_VERSION}); upgrade qdgset")
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})

    @classmethod
    def from_record(cls, rec: ObjectRecord) -> "TaskSettings":
        """The settings of a catalog row: its ``task_json``, or for older rows the columns and ``extra_json``."""
        if rec.task_json:
            return cls.from_json(rec.task_json)
        extra = rec.extra
        kw: dict[str, Any] = {f: extra[k] for f, k in LEGACY_KEYS.items() if extra.get(k) is not None}
        return cls(method=str(rec.method), protocol=str(rec.protocol), budget=int(rec.budget or 0),
                   seed=int(rec.seed or 0), **kw)


@dataclass(frozen=True)
class CoreRef:
    """The finished core object an augmentation is bootstrapped from (paths relative to the dataset)."""

    name: str
    mesh_file: str
    grasp_file: str
    mass: float | None


@dataclass(frozen=True)
class Deformation:
    """An augmentation's ``D = diag(factors)`` about ``center`` (object frame, m); ``None`` centre:
    the core's bounding-box centre (rows written before the centre was stored)."""

    index: int
    factors: tuple[float, float, float]
    center: tuple[float, float, float] | None
    linear: tuple[tuple[float, ...], ...]  # the 3x3 matrix D

    def center_for(self, core_bounds: np.ndarray) -> np.ndarray:
        return 0.5 * np.sum(core_bounds, axis=0) if self.center is None else np.asarray(self.center, float)


@dataclass(frozen=True)
class ObjectTask:
    """Everything a worker needs for one object (picklable: it travels to Dask workers)."""

    name: str
    root: str  # the dataset folder, absolute
    mesh_file: str  # relative to root
    mesh_sha256: str
    mass: float | None  # kg; None: density × volume
    source: str
    settings: TaskSettings
    core: CoreRef | None = None
    deformation: Deformation | None = None
    timeout_s: float = 0.0  # [limits] object_timeout_s; 0 = none

    @property
    def root_path(self) -> Path:
        return Path(self.root)

    def to_json(self) -> str:
        """The task as JSON (``run/task`` of its grasp file), without the machine-specific root."""
        d = asdict(self)
        d.pop("root")
        return json.dumps({"task_version": TASK_VERSION, **d}, sort_keys=True, default=float)


def object_task(rec: ObjectRecord, root: str | Path, core: ObjectRecord | None = None,
                timeout_s: float = 0.0) -> ObjectTask:
    """The task of catalog row ``rec`` (``core``: the row of its core object, done)."""
    settings = TaskSettings.from_record(rec)
    core_ref = deformation = None
    if rec.core_object is not None:
        if core is None or core.grasp_file is None:
            raise ValueError(f"{rec.name}: its core object {rec.core_object!r} has no grasp file")
        core_ref = CoreRef(name=core.name, mesh_file=core.mesh_file, grasp_file=core.grasp_file, mass=core.mass)
        aug = rec.extra.get("augmentation") or {}
        linear = rec.augmentation
        factors = aug.get("factors") or np.diag(linear).tolist()
        center = aug.get("center")
        deformation = Deformation(
            index=int(rec.augmentation_index or 0), factors=tuple(float(x) for x in factors),
            center=None if center is None else tuple(float(x) for x in center),
            linear=tuple(tuple(float(x) for x in row) for row in linear),
        )
    return ObjectTask(name=rec.name, root=str(Path(root).resolve()), mesh_file=rec.mesh_file,
                      mesh_sha256=rec.mesh_sha256, mass=rec.mass, source=rec.source or "", settings=settings,
                      core=core_ref, deformation=deformation, timeout_s=float(timeout_s or 0.0))
