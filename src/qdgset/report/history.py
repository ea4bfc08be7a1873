"""Per-generation search history (sample-efficiency curves), from wherever a run recorded it.

The search writes what it writes; the report reads the forms below and says "not recorded" when
none is present. Columns are matched by name (first alias found):

- evaluations: ``evaluations``, ``evaluations_total``, ``evals``, ``n_evaluations``, ``num_evaluations``
- robust: ``robust``, ``n_robust``, ``robust_count``, ``num_robust``, ``archive_robust``
- successes: ``successes``, ``successful``, ``success``, ``n_success``, ``num_successes``
- generation: ``generation``, ``gen``, ``iteration``

Where (per object, first found wins):

1. the grasp file: a group or compound dataset ``run/history`` or ``history`` (one dataset per
   column), a ``run/`` attribute ``history`` holding JSON (a list of records or a dict of columns),
   or ``run/`` attributes ``history_<column>`` (arrays);
2. run logs in the dataset folder, under ``logs/``, ``runs/``, ``run_logs/`` or ``history/``:
   ``<name>.jsonl|.ndjson|.json|.csv`` or ``<name>/*.jsonl|...``; and any ``*.jsonl`` there whose
   records carry ``object`` (or ``name``) = the object's name. JSON lines are records (dicts);
   records without an evaluations column are ignored (other events).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.dataset.summary import HISTORY_ALIASES

ALIASES: dict[str, tuple[str, ...]] = HISTORY_ALIASES  # one list: the catalog's summaries keep these columns
LOG_DIRS = ("logs", "runs", "run_logs", "history")
LOG_SUFFIXES = (".jsonl", ".ndjson", ".json", ".csv")


@dataclass
class History:
    """Cumulative evaluations (x) against robust / successful counts, one row per generation."""

    evaluations: np.ndarray
    robust: np.ndarray | None
    successes: np.ndarray | None
    where: str

    def __len__(self) -> int:
        return int(self.evaluations.size)


def _col(cols: dict[str, Any], key: str) -> np.ndarray | None:
    for alias in ALIASES[key]:
        if alias in cols and cols[alias] is not None:
            try:
                a = np.asarray(cols[alias], dtype=float).reshape(-1)
            except (TypeError, ValueError):
                continue
            return a
    return None


def from_columns(cols: dict[str, Any], where: str) -> History | None:
    """A history from named columns, or None when there is no usable evaluations column."""
    ev = _col(cols, "evaluations")
    if ev is None or ev.size == 0:
        return None
    rob = _col(cols, "robust")
    suc = _col(cols, "successes")
    if rob is None and suc is None:
        return None
    n = ev.size
    if (rob is not None and rob.size != n) or (suc is not None and suc.size != n):
        return None
    order = np.argsort(ev, kind="stable")
    keep = np.isfinite(ev[order])
    order = order[keep]
    return History(
        evaluations=ev[order],
        robust=None if rob is None else rob[order],
        successes=None if suc is None else suc[order],
        where=where,
    )


def from_records(records: list[dict[str, Any]], where: str) -> History | None:
    recs = [r for r in records if isinstance(r, dict) and any(a in r for a in ALIASES["evaluations"])]
    if not recs:
        return None
    keys = set().union(*(r.keys() for r in recs))
    cols = {k: [r.get(k, np.nan) for r in recs] for k in keys if any(k in ALIASES[c] for c in ALIASES)}
    for k, v in cols.items():
        cols[k] = [np.nan if x is None else x for x in v]
    return from_columns(cols, where)


def _from_json_value(data: Any, where: str) -> History | None:
    if isinstance(data, list):
        return from_records(data, where)
    if isinstance(data, dict):
        for key in ("history", "generations", "log"):
            if key in data:
                return _from_json_value(data[key], where)
        return from_columns(data, where)
    return None


def from_grasp_file(path: Path, run: dict[str, Any] | None = None) -> History | None:
    import h5py

    try:
        f = h5py.File(path, "r")
    except OSError:
        return None
    with f:
        for key in ("run/history", "history"):
            if key not in f:
                continue
            obj = f[key]
            if isinstance(obj, h5py.Group):
                cols = {k: v[()] for k, v in obj.items() if isinstance(v, h5py.Dataset)}
                h = from_columns(cols, f"{path.name}:{key}")
            elif obj.dtype.names:
                arr = obj[()]
                h = from_columns({n: arr[n] for n in obj.dtype.names}, f"{path.name}:{key}")
            else:
                h = None
            if h is not None:
                return h
        attrs = dict(run) if run is not None else ({k: v for k, v in f["run"].attrs.items()} if "run" in f else {})
    text = attrs.get("history")
    if isinstance(text, bytes):
        text = text.decode("utf-8", "replace")
    if isinstance(text, str):
        try:
            h = _from_json_value(json.loads(text), f"{path.name}:run/history")
        except ValueError:
            h = None
        if h is not None:
            return h
    cols = {k[len("history_"):]: v for k, v in attrs.items() if k.startswith("history_")}
    if cols:
        return from_columns(cols, f"{path.name}:run/history_*")
    return None


def read_log_file(path: Path, name: str | None = None) -> History | None:
    """A history from one log file (JSON lines, JSON or CSV); ``name`` filters records by object."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return None
    where = str(path)
    if path.suffix == ".csv":
        rows = list(csv.DictReader(text.splitlines()))
        return from_records(_filter(rows, name), where)
    if path.suffix == ".json":
        try:
            data = json.loads(text)
        except ValueError:
            return None
        if isinstance(data, list):
            return from_records(_filter(data, name), where)
        return _from_json_value(data, where)
    records = []
    for line in text.splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            records.append(json.loads(line))
        except ValueError:
            continue  # a truncated last line of a killed run
    return from_records(_filter(records, name), where)


def _filter(records: list[Any], name: str | None) -> list[dict[str, Any]]:
    out = []
    for r in records:
        if not isinstance(r, dict):
            continue
        who = r.get("object", r.get("name"))
        if name is not None and who is not None and str(who) != name:
            continue
        out.append(r)
    return out


class LogIndex:
    """The run logs of a dataset folder, scanned once: per-object files and shared JSON-lines logs."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.files: dict[str, list[Path]] = {}
        self.shared: dict[str, list[dict[str, Any]]] = {}
        self.shared_where: dict[str, str] = {}
        self.searched = [f"{d}/" for d in LOG_DIRS]
        for d in LOG_DIRS:
            folder = self.root / d
            if not folder.is_dir():
                continue
            for p in sorted(folder.iterdir()):
                if p.is_dir():
                    self.files.setdefault(p.name, []).extend(
                        sorted(q for q in p.iterdir() if q.is_file() and q.suffix in LOG_SUFFIXES))
                elif p.suffix in LOG_SUFFIXES:
                    self.files.setdefault(p.stem, []).append(p)
                    if p.suffix in (".jsonl", ".ndjson"):
                        self._scan_shared(p)

    def _scan_shared(self, path: Path) -> None:
        try:
            f = open(path, encoding="utf-8", errors="replace")
        except OSError:
            return
        with f:
            for line in f:
                line = line.strip()
                if not line or '"object"' not in line and '"name"' not in line:
                    continue
                try:
                    r = json.loads(line)
                except ValueError:
                    continue
                if not isinstance(r, dict):
                    continue
                who = r.get("object", r.get("name"))
                if who is None:
                    continue
                self.shared.setdefault(str(who), []).append(r)
                self.shared_where.setdefault(str(who), str(path))

    def history(self, name: str) -> History | None:
        for p in self.files.get(name, []):
            h = read_log_file(p)
            if h is not None:
                return h
        if name in self.shared:
            return from_records(self.shared[name], self.shared_where[name])
        return None


def find_history(index: LogIndex, name: str, grasp_path: Path | None,
                 run: dict[str, Any] | None = None) -> History | None:
    """The first history recorded for object ``name``: its grasp file, then the dataset's run logs."""
    if grasp_path is not None:
        h = from_grasp_file(grasp_path, run)
        if h is not None:
            return h
    return index.history(name)


#: Where :func:`find_history` looks, in words (for the report's "not recorded" panel).
SEARCHED = ("grasp files: run/history, history, run/ attribute 'history' (JSON) or 'history_*'",
            *(f"run logs: {d}/<object>.jsonl|.json|.csv, {d}/<object>/*, shared {d}/*.jsonl with 'object'"
              for d in LOG_DIRS))
