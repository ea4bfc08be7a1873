"""Agreement between two sets of binary labels: confusion counts, Cohen's kappa, precision, recall.

Plain accuracy hides what matters when one class dominates (most poses a search proposes fail):
two labellers that both say "fail" 90% of the time agree on 82% of the poses by chance alone.
Cohen's kappa, ``(p_o - p_e) / (1 - p_e)``, removes that chance agreement (1 = identical labels,
0 = no better than chance). Every benchmark that compares labels reports these figures.
"""

from __future__ import annotations

import math

import numpy as np


def confusion(pred: np.ndarray, ref: np.ndarray) -> dict:
    """Compare binary labels ``pred`` against a reference ``ref`` (same length).

    Returns ``n``, the counts ``tp`` (pred 1, ref 1), ``fp`` (1, 0), ``fn`` (0, 1), ``tn`` (0, 0),
    ``agreement`` (fraction equal), ``kappa`` (Cohen's), ``precision`` = tp / (tp + fp) and
    ``recall`` = tp / (tp + fn), and the positive rates of both. Undefined ratios are NaN; kappa is
    1.0 when both label sets are identical and constant.
    """
    x = np.asarray(pred).astype(bool).ravel()
    y = np.asarray(ref).astype(bool).ravel()
    if x.shape != y.shape:
        raise ValueError(f"label arrays of different lengths: {x.size} and {y.size}")
    tp = int(np.sum(x & y))
    fp = int(np.sum(x & ~y))
    fn = int(np.sum(~x & y))
    tn = int(np.sum(~x & ~y))
    return from_counts(tp, fp, fn, tn)


def from_counts(tp: int, fp: int, fn: int, tn: int) -> dict:
    """The figures of :func:`confusion` from the four counts (pool objects by adding counts)."""
    n = tp + fp + fn + tn
    nan = math.nan
    if n == 0:
        return {"n": 0, "tp": 0, "fp": 0, "fn": 0, "tn": 0, "agreement": nan, "kappa": nan,
                "precision": nan, "recall": nan, "pred_rate": nan, "ref_rate": nan}
    po = (tp + tn) / n
    pa = (tp + fp) / n  # predicted positive rate
    pb = (tp + fn) / n  # reference positive rate
    pe = pa * pb + (1 - pa) * (1 - pb)
    if pe >= 1.0:
        kappa = 1.0 if po == 1.0 else nan
    else:
        kappa = (po - pe) / (1 - pe)
    return {
        "n": n,
        "tp": tp,
        "fp": fp,
        "fn": fn,
        "tn": tn,
        "agreement": po,
        "kappa": kappa,
        "precision": tp / (tp + fp) if tp + fp else nan,
        "recall": tp / (tp + fn) if tp + fn else nan,
        "pred_rate": pa,
        "ref_rate": pb,
    }


def pool(parts: list[dict]) -> dict:
    """Pooled figures of several :func:`confusion` results (counts added, ratios recomputed)."""
    return from_counts(*(sum(int(p[k]) for p in parts) for k in ("tp", "fp", "fn", "tn")))
