"""The dataset catalog: ``catalog.sqlite``, one row per object (source, lineage, status, counts, checksums).

The catalog is what makes a dataset run resumable (workers *claim* pending objects and mark them
done or failed), queryable (by status, source, core/augmented) and mergeable (mesh and grasp file
checksums, code version and protocol per object).

Several processes may use one catalog at once: every process opens its own :class:`Catalog`
(never share a connection across ``fork``), writes run in short ``BEGIN IMMEDIATE`` transactions
and waiting for a lock is bounded by the busy timeout. The database is in WAL mode, which needs a
local file system (or one with working POSIX locks); on NFS pass ``journal_mode="DELETE"``.

Paths stored in the catalog (``mesh_file``, ``grasp_file``) are relative to the dataset folder,
so a dataset folder can be moved or copied as a whole.

The tables, the row type and the name rules are in :mod:`qdgset.dataset.schema` (importable from
here too); reading a whole dataset for training is :mod:`qdgset.dataset.loaders`.

This module is one class, :class:`Catalog`, whose methods share its connection and transaction
rules (claim, done, failed, requeue, queries); it is a little over 450 lines and stays whole.
"""

from __future__ import annotations

import json
import os
import sqlite3
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from qdgset.dataset.errors import DatasetError
from qdgset.dataset.graspfile import GraspSet, file_sha256, read_grasp_file
from qdgset.dataset.summary import summary_json
from qdgset.dataset.schema import (
    ADD_COLUMNS,
    CATALOG_NAME,
    COLUMNS,
    COPY_COLUMNS,
    DEFAULT_BUSY_TIMEOUT_S,
    MIGRATIONS,
    SCHEMA_VERSION,
    STATUSES,
    ObjectRecord,
    check_name,
    float_or_none,
    int_or_none,
    matrix_json,
    now_iso,
    record_from_row,
    sql_value,
    where_clause,
)


class Catalog:
    """A connection to a ``catalog.sqlite`` (use one per process; a context manager)."""

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        create: bool = False,
        busy_timeout_s: float = DEFAULT_BUSY_TIMEOUT_S,
        journal_mode: str = "WAL",
    ) -> None:
        self.path = Path(path).absolute()  # root stays right if the working directory changes
        if not create and not self.path.exists():
            raise DatasetError(f"{self.path}: no catalog here (not a qdgset dataset?)")
        if create:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._con = sqlite3.connect(str(self.path), timeout=busy_timeout_s, isolation_level=None)
            self._con.row_factory = sqlite3.Row
            self._con.execute(f"PRAGMA busy_timeout = {int(busy_timeout_s * 1000)}")
            mode = self._con.execute(f"PRAGMA journal_mode = {journal_mode}").fetchone()[0]
            if mode.upper() != journal_mode.upper() and journal_mode.upper() == "WAL":
                raise DatasetError(f"{self.path}: cannot use WAL mode here (got {mode}); pass journal_mode='DELETE'")
            self._con.execute("PRAGMA synchronous = NORMAL")
            self._migrate(create)
        except sqlite3.DatabaseError as exc:
            raise DatasetError(f"{self.path}: not a readable catalog database ({exc})") from exc

    # --- lifecycle ----------------------------------------------------------------------------
    def close(self) -> None:
        self._con.close()

    def __enter__(self) -> Catalog:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @property
    def root(self) -> Path:
        """The dataset folder (the catalog's folder)."""
        return self.path.parent

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """An exclusive-write transaction (``BEGIN IMMEDIATE``), committed on success."""
        con = self._con
        con.execute("BEGIN IMMEDIATE")
        try:
            yield con
        except BaseException:
            con.execute("ROLLBACK")
            raise
        else:
            con.execute("COMMIT")

    def _migrate(self, create: bool) -> None:
        con = self._con
        has_meta = con.execute("SELECT 1 FROM sqlite_master WHERE type='table' AND name='meta'").fetchone()
        if not has_meta and not create:
            raise DatasetError(f"{self.path}: not a qdgset catalog (no meta table)")
        with self.transaction():
            has_meta = con.execute("SELECT 1 FROM sqlite_master WHERE type='table' AND name='meta'").fetchone()
            version = 0
            if has_meta:
                row = con.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
                version = int(row[0]) if row else 0
            if version > SCHEMA_VERSION:
                raise DatasetError(
                    f"{self.path}: catalog schema version {version} is newer than this qdgset ({SCHEMA_VERSION}); upgrade qdgset"
                )
            for v in range(version + 1, SCHEMA_VERSION + 1):
                for stmt in MIGRATIONS[v].split(";"):
                    if stmt.strip():
                        con.execute(stmt)
                con.execute(
                    "INSERT INTO meta(key, value) VALUES('schema_version', ?) "
                    "ON CONFLICT(key) DO UPDATE SET value=excluded.value",
                    (str(v),),
                )
            if version == 0:
                con.execute("INSERT OR IGNORE INTO meta(key, value) VALUES('created_at', ?)", (now_iso(),))
                con.execute("INSERT OR IGNORE INTO meta(key, value) VALUES('format', 'qdgset-dataset')", ())

    # --- meta ---------------------------------------------------------------------------------
    def get_meta(self, key: str, default: str | None = None) -> str | None:
        row = self._con.execute("SELECT value FROM meta WHERE key=?", (key,)).fetchone()
        return row[0] if row else default

    def set_meta(self, key: str, value: Any) -> None:
        text = value if isinstance(value, str) else json.dumps(value, sort_keys=True, default=str)
        with self.transaction() as con:
            con.execute(
                "INSERT INTO meta(key, value) VALUES(?, ?) ON CONFLICT(key) DO UPDATE SET value=excluded.value",
                (key, text),
            )

    def meta(self) -> dict[str, str]:
        return {r[0]: r[1] for r in self._con.execute("SELECT key, value FROM meta")}

    # --- adding objects -----------------------------------------------------------------------
    def add_object(
        self,
        name: str,
        mesh_file: str | os.PathLike,
        mesh_sha256: str,
        *,
        augmentation: Any = None,
        extra: Mapping[str, Any] | None = None,
        **columns: Any,
    ) -> ObjectRecord:
        """Register an object (status ``pending``); idempotent.

        ``mesh_file`` is relative to the dataset folder (an absolute path inside it is made
        relative). Other columns: ``source, source_path, scale, mass, size`` (bounding-box
        diagonal, m), ``core_object, augmentation_index, budget, method, protocol, seed,
        bootstrap_from``. Adding a name again with the same mesh checksum returns the existing row
        unchanged; a different mesh or lineage raises DatasetError.
        """
        return self.add_objects([dict(name=name, mesh_file=mesh_file, mesh_sha256=mesh_sha256,
                                      augmentation=augmentation, extra=extra, **columns)])[0]

    def add_objects(self, objects: Iterable[Mapping[str, Any]]) -> list[ObjectRecord]:
        """:meth:`add_object` for many objects in one transaction."""
        names = []
        with self.transaction() as con:
            for spec in objects:
                spec = dict(spec)
                name = check_name(spec.pop("name"))
                mesh_file = self.relative(spec.pop("mesh_file"))
                sha = str(spec.pop("mesh_sha256"))
                aug = matrix_json(spec.pop("augmentation", None))
                extra = spec.pop("extra", None)
                unknown = set(spec) - set(ADD_COLUMNS)
                if unknown:
                    raise TypeError(f"add_object: unknown columns {sorted(unknown)}")
                existing = con.execute("SELECT * FROM objects WHERE name=?", (name,)).fetchone()
                if existing is not None:
                    if existing["mesh_sha256"] != sha:
                        raise DatasetError(
                            f"object {name!r} is already in {self.path} with a different mesh "
                            f"(sha256 {existing['mesh_sha256'][:12]}… vs {sha[:12]}…)"
                        )
                    if (spec.get("core_object") or None) != existing["core_object"]:
                        raise DatasetError(
                            f"object {name!r} is already in {self.path} with core object "
                            f"{existing['core_object']!r}, not {spec.get('core_object')!r}"
                        )
                    names.append(name)
                    continue
                ts = now_iso()
                cols = dict(spec)
                cols.update(
                    name=name,
                    mesh_file=mesh_file,
                    mesh_sha256=sha,
                    augmentation_json=aug,
                    extra_json=json.dumps(dict(extra), sort_keys=True, default=str) if extra else None,
                    created_at=ts,
                    updated_at=ts,
                    status="pending",
                )
                if cols.get("scale") is None:
                    cols["scale"] = 1.0
                if cols.get("source") is None:
                    cols["source"] = ""
                keys = list(cols)
                con.execute(
                    f"INSERT INTO objects ({', '.join(keys)}) VALUES ({', '.join('?' * len(keys))})",
                    [sql_value(cols[k]) for k in keys],
                )
                names.append(name)
        return [self.get(n) for n in names]

    def insert_record(self, record: ObjectRecord | Mapping[str, Any], **changes: Any) -> ObjectRecord:
        """Insert a full row copied from another catalog (subset, merge); the name must be new."""
        d = record.as_dict() if isinstance(record, ObjectRecord) else dict(record)
        d.update(changes)
        d.pop("id", None)
        d["updated_at"] = now_iso()
        keys = [k for k in COPY_COLUMNS if k in d]
        try:
            with self.transaction() as con:
                con.execute(
                    f"INSERT INTO objects ({', '.join(keys)}) VALUES ({', '.join('?' * len(keys))})",
                    [sql_value(d[k]) for k in keys],
                )
        except sqlite3.IntegrityError as exc:
            raise DatasetError(f"object {d.get('name')!r}: cannot insert into {self.path} ({exc})") from exc
        return self.get(d["name"])

    def insert_records(self, records: Iterable[ObjectRecord | Mapping[str, Any]]) -> int:
        """:meth:`insert_record` for many rows in one transaction (names must be new); returns how many."""
        n = 0
        ts = now_iso()
        try:
            with self.transaction() as con:
                for record in records:
                    d = record.as_dict() if isinstance(record, ObjectRecord) else dict(record)
                    d.pop("id", None)
                    d["updated_at"] = ts
                    keys = [k for k in COPY_COLUMNS if k in d]
                    con.execute(f"INSERT INTO objects ({', '.join(keys)}) VALUES ({', '.join('?' * len(keys))})",
                                [sql_value(d[k]) for k in keys])
                    n += 1
        except sqlite3.IntegrityError as exc:
            raise DatasetError(f"cannot insert into {self.path} ({exc})") from exc
        return n

    def relative(self, path: str | os.PathLike) -> str:
        """A path relative to the dataset folder (``/`` separators); relative input is kept."""
        p = Path(path)
        if p.is_absolute():
            try:
                p = p.resolve().relative_to(self.root.resolve())
            except ValueError as exc:
                raise DatasetError(f"{path}: not inside the dataset folder {self.root}") from exc
        return p.as_posix()

    def absolute(self, rel: str | os.PathLike) -> Path:
        """A catalog path (relative to the dataset folder) as an absolute path."""
        return (self.root / rel).resolve()

    # --- work queue ---------------------------------------------------------------------------
    def claim(
        self,
        worker: str,
        *,
        source: str | None = None,
        names: Sequence[str] | None = None,
        include_failed: bool = False,
        max_attempts: int | None = None,
        reclaim_after_s: float | None = None,
        wait_for_core: bool = False,
    ) -> ObjectRecord | None:
        """Atomically take the next object to work on and mark it ``running``; None when none is left.

        Takes ``pending`` objects (also ``failed`` ones with ``include_failed``, and ``running``
        ones whose heartbeat is older than ``reclaim_after_s``, i.e. whose worker died), core
        objects first, then in insertion order. With ``wait_for_core``, an augmented object is only
        taken once its core object is done (or absent from the catalog), as bootstrapping needs.
        """
        where = ["(status = 'pending'"]
        params: list[Any] = []
        if include_failed:
            where[0] += " OR status = 'failed'"
        if reclaim_after_s is not None:
            cutoff = datetime.fromtimestamp(time.time() - reclaim_after_s, timezone.utc).isoformat(timespec="milliseconds")
            where[0] += " OR (status = 'running' AND COALESCE(heartbeat_at, started_at, updated_at) <= ?)"
            params.append(cutoff)
        where[0] += ")"
        if source is not None:
            where.append("source = ?")
            params.append(source)
        if names is not None:
            names = list(names)
            where.append(f"name IN ({', '.join('?' * len(names))})")
            params.extend(names)
        if max_attempts is not None:
            where.append("attempts < ?")
            params.append(int(max_attempts))
        if wait_for_core:
            where.append(
                "(core_object IS NULL OR NOT EXISTS (SELECT 1 FROM objects c WHERE c.name = objects.core_object "
                "AND c.status != 'done'))"
            )
        sql = (
            f"SELECT name FROM objects WHERE {' AND '.join(where)} "
            "ORDER BY (core_object IS NOT NULL), id LIMIT 1"
        )
        with self.transaction() as con:
            row = con.execute(sql, params).fetchone()
            if row is None:
                return None
            ts = now_iso()
            con.execute(
                "UPDATE objects SET status='running', worker=?, attempts=attempts+1, started_at=?, heartbeat_at=?, "
                "updated_at=?, error=NULL WHERE name=?",
                (worker, ts, ts, ts, row[0]),
            )
        return self.get(row[0])

    def heartbeat(self, name: str, worker: str | None = None) -> None:
        """Tell others that the worker on ``name`` is alive (see ``reclaim_after_s``)."""
        ts = now_iso()
        with self.transaction() as con:
            con.execute("UPDATE objects SET heartbeat_at=?, updated_at=? WHERE name=?", (ts, ts, name))

    def mark_done(
        self,
        name: str,
        grasp_file: str | os.PathLike,
        *,
        grasps: GraspSet | None = None,
        sha256: str | None = None,
        verify_mesh: bool = True,
        budget: int | None = None,
    ) -> ObjectRecord:
        """Record a finished object from its grasp file (counts, evaluations, provenance, checksum).

        ``grasp_file`` is absolute or relative to the dataset folder; the file is read (unless
        ``grasps`` is given) and, with ``verify_mesh``, its ``object/file`` must name the catalog's
        mesh.
        """
        rec = self.get(name)
        path = Path(grasp_file)
        abs_path = path if path.is_absolute() else self.root / path
        g = grasps if grasps is not None else read_grasp_file(abs_path)
        if g.path is None:
            g.path = abs_path
        if verify_mesh and g.mesh_path() != self.absolute(rec.mesh_file):
            raise DatasetError(
                f"object {name!r}: grasp file {abs_path} names mesh {g.mesh_path()}, "
                f"but the catalog holds {self.absolute(rec.mesh_file)}"
            )
        c = g.counts()
        run = g.run
        ts = now_iso()
        values = dict(
            status="done",
            grasp_file=self.relative(abs_path),
            grasp_sha256=sha256 or file_sha256(abs_path),
            grasps=c["grasps"],
            successes=c["successes"],
            robust=c["robust"],
            evaluations=int_or_none(run.get("evaluations_total")),
            evaluations_valid_first=int_or_none(run.get("evaluations_valid_first")),
            elapsed_s=float_or_none(run.get("elapsed_s")),
            method=run.get("method"),
            code_version=run.get("code_version"),
            protocol=run.get("protocol"),
            seed=int_or_none(run.get("seed")),
            bootstrap_from=run.get("bootstrap_from"),
            summary_json=summary_json(g),
            error=None,
            finished_at=ts,
            updated_at=ts,
        )
        if budget is not None:
            values["budget"] = int(budget)
        self._update(name, values)
        return self.get(name)

    def mark_failed(self, name: str, error: str, *, worker: str | None = None) -> ObjectRecord:
        """Record that work on ``name`` failed with ``error`` (kept for inspection; see requeue)."""
        ts = now_iso()
        values: dict[str, Any] = dict(status="failed", error=str(error), finished_at=ts, updated_at=ts)
        if worker is not None:
            values["worker"] = worker
        self._update(name, values)
        return self.get(name)

    def requeue(self, names: Sequence[str] | None = None, *, statuses: Sequence[str] = ("failed",)) -> int:
        """Put objects back to ``pending`` (by default every failed one); return how many."""
        bad = set(statuses) - set(STATUSES)
        if bad:
            raise ValueError(f"unknown statuses {sorted(bad)}")
        sql = f"UPDATE objects SET status='pending', worker=NULL, updated_at=? WHERE status IN ({', '.join('?' * len(statuses))})"
        params: list[Any] = [now_iso(), *statuses]
        if names is not None:
            names = list(names)
            sql += f" AND name IN ({', '.join('?' * len(names))})"
            params.extend(names)
        with self.transaction() as con:
            return con.execute(sql, params).rowcount

    def update(self, name: str, **values: Any) -> ObjectRecord:
        """Set columns of one object (e.g. ``size``, ``budget``)."""
        bad = set(values) - set(COPY_COLUMNS)
        if bad:
            raise TypeError(f"unknown catalog columns {sorted(bad)}")
        if "augmentation" in values:
            values["augmentation_json"] = matrix_json(values.pop("augmentation"))
        values["updated_at"] = now_iso()
        self._update(name, values)
        return self.get(name)

    def _update(self, name: str, values: Mapping[str, Any]) -> None:
        if "status" in values and values["status"] not in STATUSES:
            raise ValueError(f"unknown status {values['status']!r}")
        keys = list(values)
        with self.transaction() as con:
            cur = con.execute(
                f"UPDATE objects SET {', '.join(f'{k}=?' for k in keys)} WHERE name=?",
                [sql_value(values[k]) for k in keys] + [name],
            )
            if cur.rowcount == 0:
                raise DatasetError(f"object {name!r} is not in {self.path}")

    # --- queries ------------------------------------------------------------------------------
    def get(self, name: str) -> ObjectRecord:
        row = self._con.execute("SELECT * FROM objects WHERE name=?", (name,)).fetchone()
        if row is None:
            raise DatasetError(f"object {name!r} is not in {self.path}")
        return record_from_row(row)

    def __contains__(self, name: object) -> bool:
        return self._con.execute("SELECT 1 FROM objects WHERE name=?", (name,)).fetchone() is not None

    def __len__(self) -> int:
        return int(self._con.execute("SELECT COUNT(*) FROM objects").fetchone()[0])

    def objects(
        self,
        *,
        status: str | Sequence[str] | None = None,
        source: str | Sequence[str] | None = None,
        kind: str | None = None,
        core_object: str | None = None,
        names: Sequence[str] | None = None,
        gripper: str | Sequence[str] | None = None,
    ) -> list[ObjectRecord]:
        """Objects matching every filter given; ``kind`` is ``core`` or ``augmented``; ``gripper`` a
        gripper name or spec path as the run's config gave it (``panda`` where none was given)."""
        where, params = where_clause(status=status, source=source, kind=kind, core_object=core_object, names=names,
                                     gripper=gripper)
        sql = "SELECT * FROM objects" + (f" WHERE {' AND '.join(where)}" if where else "") + " ORDER BY id"
        return [record_from_row(r) for r in self._con.execute(sql, params)]

    def iter_objects(self, **filters: Any) -> Iterator[ObjectRecord]:
        """:meth:`objects` one row at a time (same filters and order): a 40,000-row catalog is not
        held in memory. Uses its own connection, so the caller may write this catalog meanwhile."""
        where, params = where_clause(**filters)
        sql = "SELECT * FROM objects" + (f" WHERE {' AND '.join(where)}" if where else "") + " ORDER BY id"
        con = sqlite3.connect(str(self.path), timeout=DEFAULT_BUSY_TIMEOUT_S)
        con.row_factory = sqlite3.Row
        try:
            for r in con.execute(sql, params):
                yield record_from_row(r)
        finally:
            con.close()

    def count(self, **filters: Any) -> int:
        """How many objects match the filters of :meth:`objects`."""
        where, params = where_clause(**filters)
        sql = "SELECT COUNT(*) FROM objects" + (f" WHERE {' AND '.join(where)}" if where else "")
        return int(self._con.execute(sql, params).fetchone()[0])

    def totals(self, **filters: Any) -> dict[str, int]:
        """Summed ``grasps``, ``successes``, ``robust`` of the objects matching the filters."""
        where, params = where_clause(**filters)
        sql = ("SELECT COUNT(*), COALESCE(SUM(grasps), 0), COALESCE(SUM(successes), 0), COALESCE(SUM(robust), 0) "
               "FROM objects" + (f" WHERE {' AND '.join(where)}" if where else ""))
        n, g, s, r = self._con.execute(sql, params).fetchone()
        return {"objects": int(n), "grasps": int(g), "successes": int(s), "robust": int(r)}

    def names(self, **filters: Any) -> list[str]:
        return [r.name for r in self.objects(**filters)]

    def count_by_status(self) -> dict[str, int]:
        out = {s: 0 for s in STATUSES}
        for s, n in self._con.execute("SELECT status, COUNT(*) FROM objects GROUP BY status"):
            out[s] = n
        return out

    def summary(self) -> list[dict[str, Any]]:
        """One row per (source, kind, status): objects, grasps, successes, robust, evaluations."""
        sql = (
            "SELECT source, CASE WHEN core_object IS NULL THEN 'core' ELSE 'augmented' END AS kind, status, "
            "COUNT(*) AS objects, COALESCE(SUM(grasps), 0) AS grasps, COALESCE(SUM(successes), 0) AS successes, "
            "COALESCE(SUM(robust), 0) AS robust, COALESCE(SUM(evaluations), 0) AS evaluations "
            "FROM objects GROUP BY source, kind, status ORDER BY source, kind, status"
        )
        return [dict(r) for r in self._con.execute(sql)]

    def distinct(self, column: str) -> list[Any]:
        """Distinct non-null values of a column (e.g. ``protocol``, ``code_version``)."""
        if column not in COLUMNS:
            raise ValueError(f"unknown column {column!r}")
        return [r[0] for r in self._con.execute(f"SELECT DISTINCT {column} FROM objects WHERE {column} IS NOT NULL ORDER BY 1")]


# --------------------------------------------------------------------------------------------
# Opening catalogs
# --------------------------------------------------------------------------------------------
def catalog_path(dataset_dir: str | os.PathLike) -> Path:
    return Path(dataset_dir) / CATALOG_NAME


def create_catalog(dataset_dir: str | os.PathLike, **kwargs: Any) -> Catalog:
    """Create (or open) the catalog of a dataset folder."""
    return Catalog(catalog_path(dataset_dir), create=True, **kwargs)


def open_catalog(dataset_dir: str | os.PathLike, **kwargs: Any) -> Catalog:
    """Open an existing dataset's catalog; DatasetError when the folder is not a dataset."""
    d = Path(dataset_dir)
    if d.is_file():
        raise DatasetError(f"{d}: is a file, not a dataset folder (a dataset is the folder holding {CATALOG_NAME})")
    if not d.is_dir():
        raise DatasetError(f"{d}: no such dataset folder")
    return Catalog(catalog_path(d), create=False, **kwargs)
