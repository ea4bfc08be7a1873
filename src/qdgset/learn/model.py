"""The grasp-success model: gradient-boosted trees (scikit-learn's HistGradientBoostingClassifier)
on :mod:`qdgset.learn.features`, trained with early stopping on validation *objects*, saved as one
file that records what it was trained on (docs/learning.md).

The model file is a zip (written atomically) of data only: ``meta.json`` (format
:data:`MODEL_FORMAT`, gripper name and digest, protocol, label, feature spec, the trees' kind and
feature count, datasets, training and validation objects, figures, code version) and the trees as
``.npy`` arrays under ``trees/`` (:mod:`qdgset.learn.trees`). Loading one runs no code from it:
every array and setting is checked, and anything else is a one-line :class:`ConfigError`. Files of
format 1 held the estimator as a pickle; :func:`load_model` refuses them, and only
:func:`convert_pickled_model` with ``trust_pickle=True`` (``qdgset train --convert OLD --out NEW
--trust-pickle``) unpickles one, once, to write it in the current format.
"""

from __future__ import annotations

import copy
import io
import json
import math
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.metrics import log_loss, roc_auc_score

from qdgset import code_version
from qdgset.atomic import atomic_path
from qdgset.errors import ConfigError
from qdgset.grippers.spec import GripperSpec
from qdgset.learn.features import INPUTS, FeatureSpec, GraspFeaturizer
from qdgset.learn.trees import ARRAYS, KIND, TreeEnsemble, TreeError, load_array, save_array
from qdgset.learn.views import grasp_features

#: The model file's format: the trees as arrays (2). Format 1 (``model.pkl``, a pickle) is refused.
MODEL_FORMAT = "qdgset-grasp-model/2"
PICKLED_FORMAT = "qdgset-grasp-model/1"
#: The largest member a model file may hold, and its meta.json (bytes, uncompressed).
MAX_MEMBER_BYTES = 256 << 20
MAX_META_BYTES = 16 << 20


@dataclass
class GraspModel:
    """A fitted model and its provenance (``meta``: see the module docstring). ``estimator`` is the
    trees (:class:`~qdgset.learn.trees.TreeEnsemble`); a fitted HistGradientBoostingClassifier given
    instead is turned into one."""

    estimator: TreeEnsemble
    features: FeatureSpec
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.estimator, TreeEnsemble):
            self.estimator = TreeEnsemble.from_estimator(self.estimator)

    def check(self, gripper: GripperSpec, protocol: str | None = None) -> None:
        """ConfigError (one line) when ``gripper`` or ``protocol`` is not the model's."""
        if gripper.digest != self.meta.get("gripper_digest"):
            raise ConfigError(f"the model was trained for gripper {self.meta.get('gripper')!r}, not {gripper.name!r} "
                              "(a model serves one gripper)")
        if protocol is not None and self.meta.get("protocol") not in (None, protocol):
            raise ConfigError(f"the model learned labels of protocol {self.meta.get('protocol')!r}, not {protocol!r}")

    def score_features(self, X: np.ndarray) -> np.ndarray:
        return self.estimator.predict_proba(np.asarray(X, dtype=np.float32))[:, 1]

    def score(self, mesh, poses: np.ndarray, gripper: GripperSpec) -> np.ndarray:
        """P(robust) (N,) of ``T_object_gripper`` poses (N,4,4) on ``mesh`` (its mesh frame, m). A
        view model (``features.input == "view"``) sees one rendered view of the mesh per pose
        (:mod:`qdgset.learn.views`)."""
        self.check(gripper)
        return self.score_features(grasp_features(mesh, gripper, self.features, poses))

    def score_cloud(self, points: np.ndarray, normals: np.ndarray, areas: np.ndarray, poses: np.ndarray,
                    gripper: GripperSpec) -> np.ndarray:
        """P(robust) (N,) of poses (N,4,4) on a point cloud: ``points`` (n,3) and unit ``normals`` in
        the poses' frame (m), ``areas`` (n,) the surface each point stands for (m²; for a depth
        image, :func:`qdgset.learn.features.view_areas` of its camera-frame points). What a view
        model is for; a mesh model takes it too, though it learned from whole surfaces."""
        self.check(gripper)
        return self.score_features(GraspFeaturizer.from_cloud(points, normals, areas, gripper, self.features)(poses))

    def save(self, path: str | os.PathLike) -> Path:
        """Write the model file (format :data:`MODEL_FORMAT`) atomically; return its path."""
        path = Path(path)
        trees = self.estimator
        meta = {**self.meta, "format": MODEL_FORMAT, "features": self.features.to_dict(),
                "trees": {"kind": KIND, "n_features": trees.n_features, "n_trees": trees.n_trees}}
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
            z.writestr("meta.json", json.dumps(meta, indent=1, sort_keys=True, default=float))
            for name, a in trees.arrays().items():
                z.writestr(f"trees/{name}.npy", save_array(a))
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            Path(tmp).write_bytes(buf.getvalue())
        return path


#: What reading a zip member or an array may raise for a damaged or crafted file.
_READ_ERRORS = (zipfile.BadZipFile, zipfile.LargeZipFile, KeyError, ValueError, TypeError, OSError, EOFError,
                NotImplementedError, RuntimeError, RecursionError, MemoryError, zlib.error)


def _member(z: zipfile.ZipFile, name: str, limit: int = MAX_MEMBER_BYTES) -> bytes:
    info = z.getinfo(name)  # KeyError: missing
    if info.file_size > limit:
        raise ValueError(f"{name} holds {info.file_size:,} bytes, more than a model file's {limit:,}")
    return z.read(info)


def _read_meta(p: Path) -> tuple[dict, zipfile.ZipFile]:
    """The file's meta.json and its open zip (close it); ConfigError for what is no model file."""
    if not p.is_file():
        raise ConfigError(f"{p}: no such model file")
    try:
        z = zipfile.ZipFile(p)
    except _READ_ERRORS as exc:
        raise ConfigError(f"{p}: corrupt model file ({type(exc).__name__}: {_short(exc)})") from None
    try:
        meta = json.loads(_member(z, "meta.json", MAX_META_BYTES))
        if not isinstance(meta, dict):
            raise ValueError("meta.json is not a JSON object")
    except _READ_ERRORS as exc:
        z.close()
        raise ConfigError(f"{p}: corrupt model file ({type(exc).__name__}: {_short(exc)})") from None
    return meta, z


def _short(exc: BaseException) -> str:
    """An exception's message on one line, at most 200 characters."""
    text = " ".join(str(exc).split())
    return text if len(text) <= 200 else text[:197] + "..."


def _is_pickled(meta: dict, z: zipfile.ZipFile) -> bool:
    """A file of format 1, or older still (no format, a ``model.pkl``)."""
    return meta.get("format") == PICKLED_FORMAT or ("format" not in meta and "model.pkl" in z.namelist())


def _convert_hint(p: Path) -> str:
    return (f"{p}: a model file of the old format 1, whose estimator is a pickle (loading one runs any code it "
            f"holds), is not read; if you trust where it came from, convert it once: qdgset train --convert {p} "
            "--out NEW.qdgm --trust-pickle")


#: The feature spec's settings and the values a model file may give them.
_SPEC_INTS = {"nx": (1, 64), "ny": (1, 64), "nz": (1, 64), "points": (1, 1 << 20), "views": (1, 4096)}
_SPEC_FLOATS = {"margin": (0.0, 1.0), "half_y": (1e-4, 1.0)}
_SPEC_BOOLS = ("normals", "context")


def _read_features(d: Any) -> FeatureSpec:
    """The feature spec of a file (ValueError unless every setting is of its type and range). Files
    made before the normals channel, the context features and view input have none of them."""
    if not isinstance(d, dict):
        raise ValueError("its feature spec is not a table")
    d = {"normals": False, "context": False, "input": "mesh", **d}
    unknown = sorted(set(d) - set(_SPEC_INTS) - set(_SPEC_FLOATS) - set(_SPEC_BOOLS) - {"input"})
    if unknown:
        raise ValueError(f"its feature spec has unknown settings {unknown}")
    for k, (lo, hi) in _SPEC_INTS.items():
        if k in d and (isinstance(d[k], bool) or not isinstance(d[k], int) or not lo <= d[k] <= hi):
            raise ValueError(f"its feature spec's {k} must be a whole number from {lo} to {hi}, got {d[k]!r}")
    for k, (lo, hi) in _SPEC_FLOATS.items():
        v = d.get(k, lo)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
            raise ValueError(f"its feature spec's {k} must be a length from {lo} to {hi} m, got {v!r}")
    for k in _SPEC_BOOLS:
        if not isinstance(d[k], bool):
            raise ValueError(f"its feature spec's {k} must be true or false, got {d[k]!r}")
    if d["input"] not in INPUTS:
        raise ValueError(f"its feature spec's input {d['input']!r} is not one of {', '.join(INPUTS)}")
    return FeatureSpec(**d)


def _model_of(p: Path, meta: dict, trees: TreeEnsemble) -> GraspModel:
    """The model of a file's meta and trees (ConfigError naming the file for a bad setting)."""
    meta = dict(meta)
    try:
        feats = _read_features(meta.pop("features", None))
        for k in ("gripper", "gripper_digest"):
            if not isinstance(meta.get(k), str):
                raise ValueError(f"its {k} is not a name")
        if trees.n_features != feats.size:
            raise ValueError(f"its trees read {trees.n_features} features, its feature spec makes {feats.size}")
    except (ValueError, ConfigError) as exc:
        raise ConfigError(f"{p}: corrupt model file ({_short(exc)})") from None
    for k in ("format", "trees"):
        meta.pop(k, None)
    return GraspModel(estimator=trees, features=feats, meta=meta)


def load_model(path: str | os.PathLike) -> GraspModel:
    """Read a model file, running no code from it; ConfigError (one line, naming the file) for a
    missing, corrupt, foreign or old pickled one (that one says how to convert it)."""
    p = Path(path)
    meta, z = _read_meta(p)
    with z:
        if _is_pickled(meta, z):
            raise ConfigError(_convert_hint(p))
        if meta.get("format") != MODEL_FORMAT:
            raise ConfigError(f"{p}: not a qdgset grasp model (format {_short(repr(meta.get('format')))})")
        try:
            info = meta.get("trees")
            if not isinstance(info, dict) or info.get("kind") != KIND:
                raise ValueError(f"its trees are not of kind {KIND!r}")
            arrays = {name: load_array(_member(z, f"trees/{name}.npy")) for name in ARRAYS}
            trees = TreeEnsemble.from_arrays(arrays, info.get("n_features"))
            if info.get("n_trees") != trees.n_trees:
                raise ValueError(f"meta.json counts {info.get('n_trees')!r} trees, the arrays hold {trees.n_trees}")
        except TreeError as exc:
            raise ConfigError(f"{p}: corrupt model file (its trees: {_short(exc)})") from None
        except _READ_ERRORS as exc:
            raise ConfigError(f"{p}: corrupt model file ({type(exc).__name__}: {_short(exc)})") from None
    return _model_of(p, meta, trees)


#: The only globals a format-1 file's pickle may name (a fitted HistGradientBoostingClassifier of
#: :func:`fit`): even with ``trust_pickle`` the unpickler refuses anything else, so that a file
#: which is not what it claims stops before it calls, say, ``os.system``.
_PICKLE_GLOBALS = {
    ("numpy", "dtype"), ("numpy", "ndarray"),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "scalar"),
    ("numpy.random._pickle", "__bit_generator_ctor"), ("numpy.random._pickle", "__generator_ctor"),
    ("numpy.random._pickle", "__randomstate_ctor"),
    ("numpy.random._pcg64", "PCG64"), ("numpy.random._mt19937", "MT19937"),
    ("numpy.random.bit_generator", "SeedSequence"), ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"),
    ("numpy.random._generator", "Generator"), ("numpy.random.mtrand", "RandomState"),
    ("sklearn._loss._loss", "CyHalfBinomialLoss"), ("sklearn._loss.link", "Interval"),
    ("sklearn._loss.link", "LogitLink"), ("sklearn._loss.loss", "HalfBinomialLoss"),
    ("sklearn.ensemble._hist_gradient_boosting.binning", "_BinMapper"),
    ("sklearn.ensemble._hist_gradient_boosting.gradient_boosting", "HistGradientBoostingClassifier"),
    ("sklearn.ensemble._hist_gradient_boosting.predictor", "TreePredictor"),
    ("sklearn.preprocessing._label", "LabelEncoder"),
}


def _unpickle_estimator(data: bytes) -> Any:
    """Unpickle a format-1 file's estimator, allowing only :data:`_PICKLE_GLOBALS`. The one place
    qdgset unpickles anything: reached only from :func:`convert_pickled_model` with ``trust_pickle``."""
    import pickle  # lazy: no other code path reads a pickle

    class _Unpickler(pickle.Unpickler):
        def find_class(self, module: str, name: str) -> Any:
            if (module, name) not in _PICKLE_GLOBALS:
                raise pickle.UnpicklingError(f"it names {module}.{name}, which no qdgset model holds")
            return super().find_class(module, name)

    try:
        return _Unpickler(io.BytesIO(data)).load()
    except Exception as exc:  # whatever a broken pickle raises: one line
        raise ValueError(f"its pickle does not load: {type(exc).__name__}: {_short(exc)}") from None


def convert_pickled_model(path: str | os.PathLike, out: str | os.PathLike | None = None, *,
                          trust_pickle: bool = False) -> GraspModel:
    """The model of a format-1 file (its estimator pickled), written to ``out`` in the current
    format when given. Unpickling can run code, so ``trust_pickle`` must be True; even then only
    the globals a fitted estimator needs are allowed. ConfigError (one line) for anything that is
    not a readable format-1 model; ``out`` is written only once the model is read and checked."""
    p = Path(path)
    meta, z = _read_meta(p)
    with z:
        if meta.get("format") == MODEL_FORMAT:
            raise ConfigError(f"{p}: already a model file of the current format ({MODEL_FORMAT}); nothing to convert")
        if not _is_pickled(meta, z):
            raise ConfigError(f"{p}: not a qdgset grasp model (format {_short(repr(meta.get('format')))})")
        if not trust_pickle:
            raise ConfigError(f"{p}: converting a format-1 model file unpickles it, which runs any code it holds; "
                              "give --trust-pickle (trust_pickle=True) only if you trust where it came from")
        try:
            data = _member(z, "model.pkl")
        except _READ_ERRORS as exc:
            raise ConfigError(f"{p}: corrupt model file ({type(exc).__name__}: {_short(exc)})") from None
    try:
        est = _unpickle_estimator(data)
        trees = TreeEnsemble.from_estimator(est)
    except (TreeError, ValueError) as exc:
        raise ConfigError(f"{p}: corrupt model file ({_short(exc)})") from None
    meta = {**meta, "converted_from": {"format": meta.get("format", PICKLED_FORMAT), "file": p.name,
                                       "code_version": code_version()}}
    model = _model_of(p, meta, trees)
    if out is not None:
        model.save(out)
    return model


def fit(X: np.ndarray, y: np.ndarray, X_val: np.ndarray, y_val: np.ndarray, *, seed: int = 0,
        max_rounds: int = 400, step: int = 25, patience: int = 3, min_gain: float = 5e-4,
        on_round=None) -> tuple[HistGradientBoostingClassifier, dict]:
    """Fit boosted trees, adding ``step`` trees at a time while the validation objects' ROC AUC
    improves by at least ``min_gain`` (stop after ``patience`` steps without such a gain; keep the
    best). Trees that add less than 0.0005 of AUC per 25 cost scoring time for nothing: the score is
    one tree walk per tree and grasp. Deterministic for a seed. ``on_round(rounds, train_loss,
    val_auc)`` reports progress."""
    if len(np.unique(y)) < 2:
        raise ConfigError("the training grasps hold one label only (no robust grasp, or no failure): nothing to learn")
    est = HistGradientBoostingClassifier(max_iter=step, learning_rate=0.1, max_leaf_nodes=31, l2_regularization=1.0,
                                         early_stopping=False, random_state=int(seed), warm_start=True)
    best = (-1.0, 0, None)
    history = []
    stale = 0
    rounds = 0
    has_val = len(X_val) > 0 and len(np.unique(y_val)) == 2
    sub = min(len(y), 20_000)  # the training loss is reported on (at most) this many training grasps
    while rounds < max_rounds:
        rounds += step
        est.set_params(max_iter=rounds)
        est.fit(X, y)
        loss = float(log_loss(y[:sub], est.predict_proba(X[:sub])[:, 1], labels=[0, 1]))
        auc = float(roc_auc_score(y_val, est.predict_proba(X_val)[:, 1])) if has_val else float("nan")
        history.append({"rounds": rounds, "val_auc": auc})
        if on_round is not None:
            on_round(rounds, loss, auc)
        if not has_val:
            continue
        if auc > best[0] + min_gain:
            best, stale = (auc, rounds, copy.deepcopy(est)), 0
        else:
            stale += 1
            if stale >= patience:
                break
    if has_val and best[2] is not None:
        est = best[2]
        est.set_params(warm_start=False)
    return est, {"rounds": int(best[1] if has_val else rounds), "val_auc": float(best[0]) if has_val else None,
                 "history": history}


def split_objects(names: list[str], groups: list[str], sources: list[str], *, seed: int, share: float) -> set[str]:
    """Validation objects: whole lineage groups (a core object with its augmentations), about
    ``share`` of each source's groups, chosen by a seeded hash of the group's name (stratified)."""
    import hashlib

    by_source: dict[str, list[str]] = {}
    for g, s in sorted(set(zip(groups, sources))):
        by_source.setdefault(s, []).append(g)
    val_groups: set[str] = set()
    for s, gs in sorted(by_source.items()):
        ranked = sorted(gs, key=lambda g: hashlib.sha256(f"{seed}:{g}".encode()).hexdigest())
        k = int(round(share * len(ranked)))
        if len(ranked) >= 2:
            k = min(max(k, 1), len(ranked) - 1)
        val_groups.update(ranked[:k])
    return {n for n, g in zip(names, groups) if g in val_groups}


def meta_for(gripper: GripperSpec, protocol: str | None, label: str, **more: Any) -> dict:
    return {"gripper": gripper.name, "gripper_digest": gripper.digest, "protocol": protocol, "label": label,
            "code_version": code_version(), **more}
