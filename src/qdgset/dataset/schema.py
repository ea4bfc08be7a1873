"""The catalog's schema and row type: the ``objects`` and ``meta`` tables (docs/catalog.md), the
:class:`ObjectRecord` of one row, the columns a caller may set, the SQL filters of a query, and the
rules of an object name. :mod:`qdgset.dataset.catalog` runs the queries.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Sequence
from dataclasses import dataclass, fields
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.dataset.errors import DatasetError

#: File name of the catalog inside a dataset folder.
CATALOG_NAME = "catalog.sqlite"
#: Version of the catalog schema (``meta.schema_version``).
SCHEMA_VERSION = 3
#: Object statuses.
STATUSES = ("pending", "running", "done", "failed")
DEFAULT_BUSY_TIMEOUT_S = 60.0

SCHEMA_V1 = """
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS objects (
    id                      INTEGER PRIMARY KEY AUTOINCREMENT,
    name                    TEXT NOT NULL UNIQUE,
    source                  TEXT NOT NULL DEFAULT '',
    source_path             TEXT,
    mesh_file               TEXT NOT NULL,
    mesh_sha256             TEXT NOT NULL,
    scale                   REAL NOT NULL DEFAULT 1.0,
    mass                    REAL,
    size                    REAL,
    core_object             TEXT,
    augmentation_index      INTEGER,
    augmentation_json       TEXT,
    status                  TEXT NOT NULL DEFAULT 'pending'
                            CHECK (status IN ('pending', 'running', 'done', 'failed')),
    grasps                  INTEGER,
    successes               INTEGER,
    robust                  INTEGER,
    budget                  INTEGER,
    evaluations             INTEGER,
    evaluations_valid_first INTEGER,
    elapsed_s               REAL,
    grasp_file              TEXT,
    grasp_sha256            TEXT,
    error                   TEXT,
    method                  TEXT,
    code_version            TEXT,
    protocol                TEXT,
    seed                    INTEGER,
    bootstrap_from          TEXT,
    worker                  TEXT,
    attempts                INTEGER NOT NULL DEFAULT 0,
    created_at              TEXT NOT NULL,
    updated_at              TEXT NOT NULL,
    started_at              TEXT,
    finished_at             TEXT,
    heartbeat_at            TEXT,
    extra_json              TEXT
);
CREATE INDEX IF NOT EXISTS objects_status ON objects (status);
CREATE INDEX IF NOT EXISTS objects_source ON objects (source);
CREATE INDEX IF NOT EXISTS objects_core ON objects (core_object);
"""
#: Forward migrations: version -> SQL taking the schema from version-1 to version.
#: Version 2: ``task_json``, one object's task settings (qdgset.pipeline.objecttask.TaskSettings), and
#: its rendered camera views (``views_file``, ``views`` = how many, ``views_sha256``).
SCHEMA_V2 = """
ALTER TABLE objects ADD COLUMN task_json TEXT;
ALTER TABLE objects ADD COLUMN views_file TEXT;
ALTER TABLE objects ADD COLUMN views INTEGER;
ALTER TABLE objects ADD COLUMN views_sha256 TEXT
"""
#: Version 3: ``summary_json``, what the report draws of an object beyond its counts
#: (qdgset.dataset.summary: its quality levels, search history, transferred grasps).
SCHEMA_V3 = """
ALTER TABLE objects ADD COLUMN summary_json TEXT
"""
MIGRATIONS: dict[int, str] = {1: SCHEMA_V1, 2: SCHEMA_V2, 3: SCHEMA_V3}


def now_iso() -> str:
    """Current UTC time, ISO 8601 with milliseconds (the catalog's timestamp format)."""
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


@dataclass
class ObjectRecord:
    """One row of the ``objects`` table."""

    id: int
    name: str
    source: str
    source_path: str | None
    mesh_file: str
    mesh_sha256: str
    scale: float
    mass: float | None
    size: float | None
    core_object: str | None
    augmentation_index: int | None
    augmentation_json: str | None
    status: str
    grasps: int | None
    successes: int | None
    robust: int | None
    budget: int | None
    evaluations: int | None
    evaluations_valid_first: int | None
    elapsed_s: float | None
    grasp_file: str | None
    grasp_sha256: str | None
    error: str | None
    method: str | None
    code_version: str | None
    protocol: str | None
    seed: int | None
    bootstrap_from: str | None
    worker: str | None
    attempts: int
    created_at: str
    updated_at: str
    started_at: str | None
    finished_at: str | None
    heartbeat_at: str | None
    extra_json: str | None
    task_json: str | None = None  # schema 2: the object's task settings, versioned JSON
    views_file: str | None = None  # schema 2: its camera views (views/<name>.h5), relative to the folder
    views: int | None = None  # how many views that file holds
    views_sha256: str | None = None
    summary_json: str | None = None  # schema 3: the report's per-object summary (qdgset.dataset.summary)

    @property
    def is_augmented(self) -> bool:
        return self.core_object is not None

    @property
    def augmentation(self) -> np.ndarray | None:
        """The 3x3 deformation matrix of an augmented object (None for a core object)."""
        if self.augmentation_json is None:
            return None
        return np.asarray(json.loads(self.augmentation_json), dtype=float).reshape(3, 3)

    @property
    def extra(self) -> dict[str, Any]:
        return json.loads(self.extra_json) if self.extra_json else {}

    @property
    def summary(self) -> dict[str, Any] | None:
        """The per-object summary stored at write time (:mod:`qdgset.dataset.summary`), None where absent."""
        return json.loads(self.summary_json) if self.summary_json else None

    @property
    def task(self) -> dict[str, Any]:
        """The object's task settings as stored (``task_json``; {} for rows of older catalogs)."""
        return json.loads(self.task_json) if self.task_json else {}

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


COLUMNS = [f.name for f in fields(ObjectRecord)]
#: Columns :meth:`Catalog.add_object` accepts (besides name, mesh_file, mesh_sha256).
ADD_COLUMNS = (
    "source",
    "source_path",
    "scale",
    "mass",
    "size",
    "core_object",
    "augmentation_index",
    "budget",
    "method",
    "protocol",
    "seed",
    "bootstrap_from",
    "task_json",
)
#: Columns copied when an object row moves to another catalog (subset, merge).
COPY_COLUMNS = tuple(c for c in COLUMNS if c not in ("id",))


def matrix_json(m: Any) -> str | None:
    if m is None:
        return None
    a = np.asarray(m, dtype=float)
    if a.size != 9:
        raise ValueError(f"augmentation must be a 3x3 matrix, got shape {a.shape}")
    return json.dumps(a.reshape(3, 3).tolist())


def where_clause(
    *,
    status: str | Sequence[str] | None = None,
    source: str | Sequence[str] | None = None,
    kind: str | None = None,
    core_object: str | None = None,
    names: Sequence[str] | None = None,
    gripper: str | Sequence[str] | None = None,
) -> tuple[list[str], list[Any]]:
    """SQL conditions and their parameters for :meth:`Catalog.objects` filters. ``gripper``: the
    gripper a row was searched with (``task_json``'s ``gripper``, in older rows ``extra_json``'s; rows
    without one are the Panda's)."""
    where: list[str] = []
    params: list[Any] = []
    for col, val in (("status", status), ("source", source)):
        if val is None:
            continue
        vals = [val] if isinstance(val, str) else list(val)
        if col == "status":
            bad = set(vals) - set(STATUSES)
            if bad:
                raise DatasetError(f"unknown status {sorted(bad)}; statuses: {', '.join(STATUSES)}")
        where.append(f"{col} IN ({', '.join('?' * len(vals))})")
        params.extend(vals)
    if kind is not None:
        if kind == "core":
            where.append("core_object IS NULL")
        elif kind == "augmented":
            where.append("core_object IS NOT NULL")
        else:
            raise DatasetError(f"kind must be 'core' or 'augmented', not {kind!r}")
    if core_object is not None:
        where.append("core_object = ?")
        params.append(core_object)
    if gripper is not None:
        vals = [gripper] if isinstance(gripper, str) else list(gripper)
        # the task's gripper (schema 2), else extra_json's (older rows), else the Panda
        where.append("COALESCE(json_extract(task_json, '$.gripper'), json_extract(extra_json, '$.gripper'), 'panda') "
                     f"IN ({', '.join('?' * len(vals))})")
        params.extend(vals)
    if names is not None:
        names = list(names)
        where.append(f"name IN ({', '.join('?' * len(names))})" if names else "0")
        params.extend(names)
    return where, params


def record_from_row(row: sqlite3.Row) -> ObjectRecord:
    return ObjectRecord(**{k: row[k] for k in COLUMNS})


def sql_value(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, Path):
        return v.as_posix()
    return v


def int_or_none(v: Any) -> int | None:
    return None if v is None else int(v)


def float_or_none(v: Any) -> float | None:
    return None if v is None else float(v)


NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-+")


def check_name(name: str) -> str:
    """An object name must be usable as a file name on every system: ``[A-Za-z0-9._+-]``, 1–200 chars."""
    name = str(name)
    if not name or len(name) > 200 or name[0] == "." or not set(name) <= NAME_CHARS:
        raise DatasetError(
            f"object name {name!r} is not usable as a file name (letters, digits, '._+-', not starting with '.')"
        )
    return name


def safe_name(text: str) -> str:
    """Turn any string into a valid object name (other characters become ``_``)."""
    s = "".join(c if c in NAME_CHARS else "_" for c in str(text)).lstrip(".")
    return (s or "object")[:200]
