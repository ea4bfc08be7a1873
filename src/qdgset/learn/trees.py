"""Boosted trees as plain arrays: what a grasp model file stores instead of a pickle (docs/learning.md,
"The model file").

A :class:`TreeEnsemble` is a fitted binary :class:`~sklearn.ensemble.HistGradientBoostingClassifier`
reduced to what its probability needs: every tree's node array (one structured array
:data:`NODE_DTYPE`, the trees one after the other, ``offsets`` where each begins), the baseline
(log-odds before any tree) and the classes. Making a :class:`TreeEnsemble` checks every array
(dtype, shape, child and feature indices, finite values) so that a crafted file is refused in one
line rather than read out of bounds or walked forever: a node's children come after it in its own
tree, hence every walk ends within the tree's node count.

Scoring adds up the trees' leaf values in the estimator's own order and with scikit-learn's own
compiled tree walk (its ``TreePredictor`` rebuilt from the node arrays), then applies the logistic
function as the estimator does: the probabilities are bit-identical to the estimator's
``predict_proba`` and as fast. Where that class is not importable (a later scikit-learn may move
it), a numpy walk gives the same numbers, more slowly.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: One tree node, little-endian and platform-independent: scikit-learn's predictor record
#: (``sklearn.ensemble._hist_gradient_boosting.common.PREDICTOR_RECORD_DTYPE`` on a 64-bit
#: machine). Scoring reads ``value``, ``feature_idx``, ``num_threshold``, ``missing_go_to_left``,
#: ``left``, ``right`` and ``is_leaf``; the rest is the training's record (samples, gain, depth, bin).
NODE_DTYPE = np.dtype([
    ("value", "<f8"), ("count", "<u4"), ("feature_idx", "<i8"), ("num_threshold", "<f8"),
    ("missing_go_to_left", "u1"), ("left", "<u4"), ("right", "<u4"), ("gain", "<f8"), ("depth", "<u4"),
    ("is_leaf", "u1"), ("bin_threshold", "u1"), ("is_categorical", "u1"), ("bitset_idx", "<u4"),
])
#: The arrays of a model file, by member name, and their dtypes.
ARRAYS = {"nodes": NODE_DTYPE, "offsets": np.dtype("<i8"), "baseline": np.dtype("<f8"), "classes": np.dtype("<i8")}
#: What ``meta.json`` calls this kind of model.
KIND = "hist-gradient-boosting"


class TreeError(ValueError):
    """Arrays that are no valid tree ensemble (the caller names the file)."""


@dataclass(eq=False)
class TreeEnsemble:
    """A binary boosted-tree classifier as arrays, checked when made (:class:`TreeError`); also
    :meth:`from_arrays` and :meth:`from_estimator`. ``predict_proba`` is the estimator's."""

    nodes: np.ndarray  # (n_nodes,) NODE_DTYPE, the trees one after the other
    offsets: np.ndarray  # (n_trees + 1,) int64: tree t is nodes[offsets[t]:offsets[t + 1]]
    baseline: np.ndarray  # (1,) float64: the raw prediction (log-odds) before any tree
    classes: np.ndarray  # (2,) int64: [0, 1]; the probability is the second class's
    n_features: int
    _predictors: list | None = field(default=None, init=False, repr=False)  # scikit-learn's, built on first use

    def __post_init__(self) -> None:
        """Check every array (:class:`TreeError`): a TreeEnsemble that exists is safe to walk."""
        n_features = self.n_features
        if isinstance(n_features, bool) or not isinstance(n_features, int) or not 1 <= n_features <= 1 << 24:
            raise TreeError(f"n_features must be a whole number from 1, got {n_features!r}")
        for name, dtype in ARRAYS.items():
            a = getattr(self, name)
            if not isinstance(a, np.ndarray):
                raise TreeError(f"{name}: missing or not an array")
            if a.dtype != dtype:
                want = "the node record (NODE_DTYPE)" if dtype.names else str(dtype)
                got = "another record" if a.dtype.names else str(a.dtype)
                raise TreeError(f"{name}: dtype {got} is not {want}")
            if a.ndim != 1:
                raise TreeError(f"{name}: {a.ndim} dimensions, not 1")
            setattr(self, name, np.array(a, copy=True))  # the checked arrays are the ensemble's own
        nodes, offsets, baseline, classes = self.nodes, self.offsets, self.baseline, self.classes
        if baseline.shape != (1,) or not np.isfinite(baseline).all():
            raise TreeError(f"baseline must be one finite number, got shape {baseline.shape}")
        if classes.shape != (2,) or classes.tolist() != [0, 1]:
            raise TreeError(f"classes must be [0, 1], got {classes.tolist()[:4]}")
        n = len(nodes)
        if len(offsets) < 2 or offsets[0] != 0 or offsets[-1] != n or (np.diff(offsets) < 1).any():
            raise TreeError(f"offsets must rise from 0 to the {n} nodes, each tree at least one node")
        size = np.repeat(np.diff(offsets), np.diff(offsets))  # each node's tree size
        local = np.arange(n, dtype=np.int64) - np.repeat(offsets[:-1], np.diff(offsets))  # index within its tree
        leaf = nodes["is_leaf"]
        if ((leaf > 1) | (nodes["missing_go_to_left"] > 1)).any():
            raise TreeError("is_leaf and missing_go_to_left must be 0 or 1")
        if nodes["is_categorical"].any():
            raise TreeError("categorical splits are not part of a grasp model")
        if not np.isfinite(nodes["value"]).all():
            raise TreeError("a node value is not finite")
        split = leaf == 0
        for side in ("left", "right"):
            child = nodes[side][split].astype(np.int64)
            if ((child <= local[split]) | (child >= size[split])).any():
                raise TreeError(f"a split's {side} child is not a later node of its own tree")
        feat = nodes["feature_idx"][split]
        if ((feat < 0) | (feat >= n_features)).any():
            raise TreeError(f"a split reads a feature outside 0 to {n_features - 1}")
        if np.isnan(nodes["num_threshold"][split]).any():
            raise TreeError("a split's threshold is NaN")

    @classmethod
    def from_arrays(cls, arrays: dict[str, Any], n_features: Any) -> "TreeEnsemble":
        """The ensemble of ``arrays`` (:data:`ARRAYS`' names); :class:`TreeError` on anything that is
        not exactly what :meth:`arrays` writes or not a valid set of trees over ``n_features`` columns."""
        return cls(**{name: arrays.get(name) for name in ARRAYS}, n_features=n_features)

    @classmethod
    def from_estimator(cls, est: Any) -> "TreeEnsemble":
        """The trees of a fitted binary ``HistGradientBoostingClassifier`` with numeric features
        (what :func:`qdgset.learn.model.fit` makes); checked as :meth:`from_arrays` checks a file."""
        from sklearn.ensemble import HistGradientBoostingClassifier  # lazy: loading a file needs no estimator

        if not isinstance(est, HistGradientBoostingClassifier):
            raise TreeError(f"not a HistGradientBoostingClassifier but {type(est).__name__}")
        predictors = getattr(est, "_predictors", None)
        if predictors is None:
            raise TreeError("the estimator is not fitted")
        if getattr(est, "n_trees_per_iteration_", None) != 1 or len(getattr(est, "classes_", ())) != 2:
            raise TreeError("not a binary classifier")
        if getattr(est, "is_categorical_", None) is not None and np.any(est.is_categorical_):
            raise TreeError("categorical features are not part of a grasp model")
        if not predictors or any(len(r) != 1 for r in predictors):
            raise TreeError("not one tree per boosting round")
        trees = [np.asarray(r[0].nodes).astype(NODE_DTYPE, casting="same_kind") for r in predictors]
        nodes = np.concatenate(trees)
        offsets = np.concatenate([[0], np.cumsum([len(t) for t in trees])]).astype("<i8")
        return cls.from_arrays({"nodes": nodes, "offsets": offsets,
                                "baseline": np.asarray(est._baseline_prediction, dtype="<f8").reshape(-1),
                                "classes": np.asarray(est.classes_).astype("<i8")}, int(est.n_features_in_))

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays to store, by :data:`ARRAYS` name."""
        return {"nodes": self.nodes, "offsets": self.offsets, "baseline": self.baseline, "classes": self.classes}

    @property
    def n_trees(self) -> int:
        return len(self.offsets) - 1

    def raw_predict(self, X: np.ndarray) -> np.ndarray:
        """(N,) float64 log-odds: the baseline plus every tree's leaf value, added tree by tree."""
        X = np.asarray(X, dtype=np.float64)  # as the estimator converts its input
        if X.ndim != 2 or X.shape[1] != self.n_features:
            raise ValueError(f"features of shape {X.shape}, the model reads (N, {self.n_features})")
        raw = np.zeros((len(X), 1), dtype=np.float64, order="F")
        raw += self.baseline
        out = raw[:, 0]
        walk = self._compiled_walk()
        for t in range(self.n_trees):
            out += walk(t, X)
        return out

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """(N, 2) class probabilities, as ``HistGradientBoostingClassifier.predict_proba``."""
        from scipy.special import expit

        raw = self.raw_predict(X)
        proba = np.empty((len(raw), 2), dtype=np.float64)
        proba[:, 1] = expit(raw)
        proba[:, 0] = 1 - proba[:, 1]
        return proba

    def _tree(self, t: int) -> np.ndarray:
        return self.nodes[self.offsets[t]:self.offsets[t + 1]]

    def _compiled_walk(self):
        """``walk(tree, X) -> (N,)`` leaf values: scikit-learn's compiled walk where it imports, else numpy."""
        try:
            from sklearn.ensemble._hist_gradient_boosting.common import PREDICTOR_RECORD_DTYPE
            from sklearn.ensemble._hist_gradient_boosting.predictor import TreePredictor
            from sklearn.utils._openmp_helpers import _openmp_effective_n_threads
        except ImportError:  # pragma: no cover - a scikit-learn whose internals moved
            return self.numpy_walk
        predictors = self._predictors
        if predictors is None:  # built whole, then published: a second thread sees none or all of it
            empty = np.zeros((0, 8), dtype=np.uint32)
            predictors = []
            for t in range(self.n_trees):
                rec = np.zeros(len(self._tree(t)), dtype=PREDICTOR_RECORD_DTYPE)
                for name in rec.dtype.names:
                    if name in NODE_DTYPE.names:
                        rec[name] = self._tree(t)[name]
                predictors.append(TreePredictor(rec, empty, empty))
            self._predictors = predictors
        known = np.zeros((0, 8), dtype=np.uint32)
        f_idx = np.zeros(self.n_features, dtype=np.uint32)
        threads = _openmp_effective_n_threads()
        return lambda t, X: predictors[t].predict(X, known, f_idx, threads)

    def numpy_walk(self, t: int, X: np.ndarray) -> np.ndarray:
        """(N,) tree ``t``'s leaf value for each row of ``X`` (float64), in numpy: the same
        comparisons as the compiled walk (``x <= threshold`` goes left, NaN as the split says)."""
        nodes = self._tree(t)
        leaf = nodes["is_leaf"].astype(bool)
        feat = np.where(leaf, 0, nodes["feature_idx"])
        left, right = nodes["left"].astype(np.intp), nodes["right"].astype(np.intp)
        at = np.zeros(len(X), dtype=np.intp)
        rows = np.arange(len(X))
        for _ in range(len(nodes)):  # children come later: no walk is longer than the tree
            go = ~leaf[at]
            if not go.any():
                break
            x = X[rows, feat[at]]
            to_left = np.where(np.isnan(x), nodes["missing_go_to_left"][at].astype(bool), x <= nodes["num_threshold"][at])
            at = np.where(go, np.where(to_left, left[at], right[at]), at)
        return nodes["value"][at].copy()


def save_array(a: np.ndarray) -> bytes:
    """``a`` as ``.npy`` bytes (no pickle)."""
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=False)
    return buf.getvalue()


def load_array(data: bytes) -> np.ndarray:
    """An array from ``.npy`` bytes (format 1.0 or 2.0) without unpickling anything: ValueError for
    anything else (a pickle, an object dtype, an ``.npz``, a header whose shape the bytes do not fill)."""
    from numpy.lib import format as npy

    fp = io.BytesIO(data)
    version = npy.read_magic(fp)  # ValueError unless the .npy magic string
    if version == (1, 0):
        shape, fortran, dtype = npy.read_array_header_1_0(fp)
    elif version == (2, 0):
        shape, fortran, dtype = npy.read_array_header_2_0(fp)
    else:
        raise ValueError(f".npy format {version} is not read")
    if dtype.hasobject:
        raise ValueError("an object array (it would be a pickle)")
    count = 1
    for d in shape:
        count *= int(d)
    if count * dtype.itemsize != len(data) - fp.tell():
        raise ValueError(f"the header says {count:,} items of {dtype.itemsize} bytes, the data are {len(data) - fp.tell():,} bytes")
    a = np.frombuffer(data, dtype=dtype, count=count, offset=fp.tell())
    return a.reshape(shape, order="F" if fortran else "C").copy()
