"""Per-object summaries stored in the catalog at write time (column ``summary_json``, docs/catalog.md),
so that the report draws 40,000 objects without opening 40,000 grasp files.

:func:`grasp_summary` reduces a :class:`~qdgset.dataset.grasps.GraspSet` to what the report's
figures need beyond the catalog's counts:

- ``quality``: the measured DR qualities of the successes (NaN left out) as distinct ``levels`` and
  their ``counts`` (exact float64 values, so shares and means are those of the arrays), or, where an
  object has more than :data:`MAX_LEVELS` distinct values, ``hist`` (counts on :data:`QUALITY_EDGES`),
  ``n`` and ``sum``;
- ``hold``: the same for the hold estimates of the successes (``hold_estimate``, the posterior mean
  of the hold probability, docs/protocols.md "The robust label"), only where the file carries them
  (:func:`hold_summary`; files written before have none, and summaries of version 1 never have it);
- ``history``: the per-generation search history of ``run/history`` (JSON records) or ``run/history_*``
  (arrays), as columns named in :data:`HISTORY_ALIASES` (at most :data:`MAX_HISTORY_ROWS` rows, evenly
  thinned, the last kept), or None;
- ``transferred``: successful transferred grasps where the run records them (:func:`transfer_carried_over`).

A few hundred bytes per object. Rows written before this column have none; the report reads their
grasp files as before.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from qdgset.dataset.grasps import GraspSet

#: 2: ``hold`` where the file has hold estimates (a version-2 summary without it: the file has none);
#: 1: no ``hold`` whatever the file holds.
SUMMARY_VERSION = 2
#: An object's qualities are stored as exact levels up to this many distinct values.
MAX_LEVELS = 64
#: Bin edges of the quality (and hold estimate) histogram (0-1 in steps of 0.05), as the report draws it.
QUALITY_EDGES = np.linspace(0.0, 1.0, 21)
#: History rows kept per object.
MAX_HISTORY_ROWS = 64
#: Column names a history may use, per quantity (the report takes the first one found).
HISTORY_ALIASES: dict[str, tuple[str, ...]] = {
    "evaluations": ("evaluations", "evaluations_total", "evals", "n_evaluations", "num_evaluations"),
    "robust": ("robust", "n_robust", "robust_count", "num_robust", "archive_robust"),
    "successes": ("successes", "successful", "success", "n_success", "num_successes"),
    "generation": ("generation", "gen", "iteration"),
}
_HISTORY_NAMES = {a for names in HISTORY_ALIASES.values() for a in names}


def quality_summary(quality: np.ndarray, success: np.ndarray) -> dict[str, Any]:
    """The measured values of a [0, 1] label over the successes (NaN left out): the qualities, or the
    hold estimates (see the module docstring)."""
    q = np.asarray(quality, dtype=float)[np.asarray(success).astype(bool)]
    q = q[np.isfinite(q)]
    levels, counts = np.unique(q, return_counts=True)
    if levels.size <= MAX_LEVELS:
        return {"levels": levels.tolist(), "counts": counts.tolist()}
    hist, _ = np.histogram(q, bins=QUALITY_EDGES)
    return {"hist": hist.tolist(), "n": int(q.size), "sum": float(q.sum())}


def hold_summary(labels: Mapping[str, np.ndarray]) -> dict[str, Any] | None:
    """:func:`quality_summary` of the successes' ``hold_estimate``, or None where ``labels`` has none."""
    if "hold_estimate" not in labels:
        return None
    return quality_summary(labels["hold_estimate"], labels["success"])


def transfer_carried_over(info: Any) -> int | None:
    """Successful transferred grasps from a transfer summary (the pipeline's ``{"transferred",
    "carried_over", "rate", "threshold", "success"}``, as a dict or JSON text)."""
    if isinstance(info, (str, bytes)):
        try:
            info = json.loads(info)
        except ValueError:
            return None
    if isinstance(info, dict) and info.get("carried_over") is not None:
        try:
            return int(info["carried_over"])
        except (TypeError, ValueError):
            return None
    return None


def run_transferred(run: Mapping[str, Any]) -> int | None:
    """Successful transferred grasps recorded in a run record, or None."""
    n = transfer_carried_over(run.get("transfer"))
    for key in ("transfer_successes", "bootstrap_successes"):
        v = run.get(key)
        if n is None and v is not None:
            try:
                n = int(v)
            except (TypeError, ValueError):
                pass
    return n


def _thin(n: int) -> np.ndarray:
    """Row indices keeping at most MAX_HISTORY_ROWS of n, evenly spread, first and last included."""
    if n <= MAX_HISTORY_ROWS:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, MAX_HISTORY_ROWS)).astype(int))


def _number(v: Any) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if np.isfinite(x) else None


def history_columns(run: Mapping[str, Any]) -> dict[str, list] | None:
    """The run's per-generation history as named columns (None where it records none)."""
    text = run.get("history")
    cols: dict[str, list] = {}
    if isinstance(text, bytes):
        text = text.decode("utf-8", "replace")
    if isinstance(text, str):
        try:
            data = json.loads(text)
        except ValueError:
            data = None
        if isinstance(data, dict):
            data = next((data[k] for k in ("history", "generations", "log") if k in data), data)
        if isinstance(data, list):
            recs = [r for r in data if isinstance(r, dict) and any(a in r for a in HISTORY_ALIASES["evaluations"])]
            keys = sorted({k for r in recs for k in r if k in _HISTORY_NAMES})
            cols = {k: [_number(r.get(k)) for r in recs] for k in keys}
        elif isinstance(data, dict):
            cols = {k: [_number(x) for x in np.atleast_1d(np.asarray(v, dtype=object))]
                    for k, v in data.items() if k in _HISTORY_NAMES}
    if not cols:
        cols = {k[len("history_"):]: [_number(x) for x in np.atleast_1d(np.asarray(v, dtype=object)).reshape(-1)]
                for k, v in run.items() if k.startswith("history_") and k[len("history_"):] in _HISTORY_NAMES}
    if not cols or not any(k in cols for k in HISTORY_ALIASES["evaluations"]):
        return None
    n = max(len(v) for v in cols.values())
    if any(len(v) != n for v in cols.values()):
        return None
    keep = _thin(n)
    return {k: [v[i] for i in keep] for k, v in cols.items()}


def grasp_summary(g: GraspSet) -> dict[str, Any]:
    """The report's per-object summary of a grasp set (module docstring)."""
    out: dict[str, Any] = {
        "v": SUMMARY_VERSION,
        "quality": quality_summary(g.labels["quality"], g.labels["success"]),
    }
    hold = hold_summary(g.labels)
    if hold is not None:
        out["hold"] = hold
    out["history"] = history_columns(g.run)
    out["transferred"] = run_transferred(g.run)
    return out


def summary_json(g: GraspSet) -> str:
    """:func:`grasp_summary` as the catalog stores it (compact JSON)."""
    return json.dumps(grasp_summary(g), separators=(",", ":"), allow_nan=False)
