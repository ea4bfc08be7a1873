"""``qdgset train``: learn a grasp-success model from qdgset datasets or grasp files (docs/learning.md).

Every done object of every dataset (or every grasp file given) contributes its grasps, at most
``max_per_object`` of them (a seeded subsample), with the label ``robust`` (qdgset's) or ``flex``
(ACRONYM's FleX label that ``qdgset import-acronym`` keeps in ``grasps/qualities/acronym``). Objects
are split into training and validation objects, never grasps: a core object and its augmentations
go to the same side, and each source contributes about ``val_share`` of its objects to validation.
The model is :func:`qdgset.learn.model.fit` (early stopping on the validation objects' ROC AUC).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qdgset.dataset.catalog import open_catalog
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.graspfile import read_grasp_file
from qdgset.errors import ConfigError
from qdgset.grippers.retarget import file_gripper
from qdgset.learn.features import FeatureSpec
from qdgset.learn.model import GraspModel, fit, meta_for, split_objects
from qdgset.learn.views import grasp_features
from qdgset.objects.load import load_object_mesh

LABELS = ("robust", "flex")


@dataclass
class _Object:
    name: str
    group: str
    source: str
    grasp_path: Path


def _objects(inputs: list[str | os.PathLike]) -> list[_Object]:
    out: list[_Object] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            with open_catalog(p) as cat:
                for r in cat.objects(status="done"):
                    # grouped by the object's own name: the same object in two inputs stays on one side
                    out.append(_Object(f"{p.name}/{r.name}", r.core_object or r.name, r.source or "",
                                       cat.absolute(r.grasp_file)))
        elif p.is_file():
            out.append(_Object(p.stem, p.stem, "file", p))
        else:
            raise ConfigError(f"{p}: no such dataset folder or grasp file")
    if not out:
        raise ConfigError("no done object in the inputs: nothing to train on")
    return out


def _labels(g, label: str, where: Path) -> np.ndarray:
    if label == "robust":
        return np.asarray(g.labels["robust"], dtype=np.int8)
    y = g.extra_qualities.get("acronym/object_in_gripper")
    if y is None:
        raise ConfigError(f"{where}: no FleX label (grasps/qualities/acronym/object_in_gripper: import ACRONYM files "
                          "with `qdgset import-acronym`)")
    return (np.asarray(y) > 0).astype(np.int8)


def train_model(inputs: list[str | os.PathLike], *, label: str = "robust", seed: int = 0, val_share: float = 0.2,
                max_per_object: int = 5000, max_trees: int = 400, features: FeatureSpec = FeatureSpec(),
                max_train_grasps: int | None = None, log=print) -> GraspModel:
    """A fitted :class:`GraspModel` and its provenance (see the module docstring). ``max_train_grasps``:
    a seeded subsample of the training grasps of that size (to compare label sources at equal counts)."""
    if label not in LABELS:
        raise ConfigError(f"unknown label {label!r}; choose one of {', '.join(LABELS)}")
    if not (0.0 < val_share < 1.0):
        raise ConfigError(f"the validation share must be in (0, 1), got {val_share}")
    if max_per_object < 1:
        raise ConfigError("max_per_object must be at least 1")
    objs = _objects(inputs)
    val = split_objects([o.name for o in objs], [o.group for o in objs], [o.source for o in objs],
                        seed=seed, share=val_share)
    t0 = time.perf_counter()
    X_tr, y_tr, X_va, y_va = [], [], [], []
    gripper = protocol = None
    for i, o in enumerate(objs):
        try:
            g = read_grasp_file(o.grasp_path)
        except DatasetError as exc:
            raise ConfigError(str(exc)) from exc
        if g.hand is not None:  # the features are a parallel-jaw hand's swept volume (docs/learning.md)
            raise ConfigError(f"{o.grasp_path}: grasps of the hand {g.gripper_type!r}: the grasp model learns "
                              "parallel-jaw grasps only (so far)")
        gr = file_gripper(g.run)
        if gripper is None:
            gripper = gr
        elif gr.digest != gripper.digest:
            raise ConfigError(f"{o.grasp_path}: made with gripper {gr.name!r}, the others with {gripper.name!r} "
                              "(a model serves one gripper: train on one gripper's objects)")
        p = str(g.run.get("protocol"))
        if label == "robust":
            if protocol is None:
                protocol = p
            elif p != protocol:
                raise ConfigError(f"{o.grasp_path}: labelled under protocol {p!r}, the others under {protocol!r}")
        y = _labels(g, label, o.grasp_path)
        rows = np.arange(len(y))
        if len(rows) > max_per_object:
            rows = np.sort(np.random.default_rng([seed, i]).choice(len(rows), max_per_object, replace=False))
        mesh, _ = load_object_mesh(g.mesh_path(), repair=False)
        if g.obj.scale != 1.0:
            mesh.apply_scale(g.obj.scale)
        X = grasp_features(mesh, gripper, features, g.transforms[rows])
        (X_va if o.name in val else X_tr).append(X)
        (y_va if o.name in val else y_tr).append(y[rows])
        if log and (i + 1) % 10 == 0:
            log(f"features: {i + 1}/{len(objs)} objects ({time.perf_counter() - t0:.0f} s)")
    Xt, yt = np.concatenate(X_tr), np.concatenate(y_tr)
    if max_train_grasps is not None and len(yt) > max_train_grasps:
        keep = np.sort(np.random.default_rng([seed, 0x5B]).choice(len(yt), int(max_train_grasps), replace=False))
        Xt, yt = Xt[keep], yt[keep]
    Xv = np.concatenate(X_va) if X_va else np.zeros((0, features.size), np.float32)
    yv = np.concatenate(y_va) if y_va else np.zeros(0, np.int8)
    if log:
        log(f"{len(objs) - len(val)} training objects ({len(yt):,} grasps, {yt.mean():.1%} {label}), "
            f"{len(val)} validation objects ({len(yv):,} grasps)")
    t1 = time.perf_counter()
    est, figures = fit(Xt, yt, Xv, yv, seed=seed, max_rounds=max_trees, on_round=None if not log else (
        lambda r, loss, auc: log(f"trees {r}: train loss {loss:.4f}, validation ROC AUC {auc:.4f}")))
    meta = meta_for(gripper, protocol, label, datasets=[str(Path(x).resolve()) for x in inputs],
                    train_objects=sorted(o.name for o in objs if o.name not in val), val_objects=sorted(val),
                    train_grasps=int(len(yt)), val_grasps=int(len(yv)), seed=int(seed), max_per_object=int(max_per_object),
                    max_train_grasps=None if max_train_grasps is None else int(max_train_grasps),
                    fit=figures, seconds={"features": t1 - t0, "fit": time.perf_counter() - t1})
    return GraspModel(estimator=est, features=features, meta=meta)
