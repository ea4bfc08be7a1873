"""The grasp-success model: gradient-boosted trees (scikit-learn's HistGradientBoostingClassifier)
on :mod:`qdgset.learn.features`, trained with early stopping on validation *objects*, saved as one
file that records what it was trained on (docs/learning.md).

The model file is a zip (written atomically): ``meta.json`` (format, gripper name and digest,
protocol, label, feature spec, datasets, training and validation objects, figures, code version)
and ``model.pkl`` (the fitted estimator, pickled; only load model files you trust, as with any
pickle).
"""

from __future__ import annotations

import io
import json
import os
import pickle
import zipfile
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
from qdgset.learn.features import FeatureSpec, GraspFeaturizer
from qdgset.learn.views import grasp_features

MODEL_FORMAT = "qdgset-grasp-model/1"


@dataclass
class GraspModel:
    """A fitted model and its provenance (``meta``: see the module docstring)."""

    estimator: HistGradientBoostingClassifier
    features: FeatureSpec
    meta: dict = field(default_factory=dict)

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
        path = Path(path)
        meta = {"format": MODEL_FORMAT, "features": self.features.to_dict(), **self.meta}
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
            z.writestr("meta.json", json.dumps(meta, indent=1, sort_keys=True, default=float))
            z.writestr("model.pkl", pickle.dumps(self.estimator, protocol=4))
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            Path(tmp).write_bytes(buf.getvalue())
        return path


def load_model(path: str | os.PathLike) -> GraspModel:
    """Read a model file; ConfigError naming the file for a missing, corrupt or foreign one."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: no such model file")
    try:
        with zipfile.ZipFile(p) as z:
            meta = json.loads(z.read("meta.json"))
            if meta.get("format") != MODEL_FORMAT:
                raise ConfigError(f"{p}: not a qdgset grasp model (format {meta.get('format')!r})")
            est = pickle.loads(z.read("model.pkl"))
    except ConfigError:
        raise
    except (zipfile.BadZipFile, KeyError, ValueError, pickle.UnpicklingError, EOFError, AttributeError,
            ModuleNotFoundError) as exc:
        raise ConfigError(f"{p}: corrupt model file ({type(exc).__name__}: {exc})") from exc
    # files made before the normals channel, the context features and view input have none of them
    try:
        feats = FeatureSpec(**{"normals": False, "context": False, "input": "mesh", **meta.pop("features")})
    except (TypeError, ConfigError) as exc:
        raise ConfigError(f"{p}: corrupt model file (its feature spec: {exc})") from exc
    meta.pop("format", None)
    return GraspModel(estimator=est, features=feats, meta=meta)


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
            best, stale = (auc, rounds, pickle.dumps(est)), 0
        else:
            stale += 1
            if stale >= patience:
                break
    if has_val and best[2] is not None:
        est = pickle.loads(best[2])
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
