"""Learn: a grasp-success model on the object's surface around the hand (docs/learning.md).
Imports objects-level geometry, the gripper spec and the camera views of :mod:`qdgset.observe` only, so
that the search may use a model; the training driver that reads datasets is
:mod:`qdgset.pipeline.training`.

Quick use::

    from qdgset.learn import load_model
    from qdgset.grippers import load_gripper

    model = load_model("model.qdgm")
    p = model.score(mesh, poses, load_gripper(model.meta["gripper"]))   # (N,) P(robust)

Modules:

- :mod:`~qdgset.learn.features` :class:`GraspFeaturizer`, the surface in the gripper frame as a grid;
- :mod:`~qdgset.learn.views` the camera-view input: one rendered view per grasp, :func:`grasp_features`;
- :mod:`~qdgset.learn.model` :class:`GraspModel`, fitting with early stopping on objects, the model file;
- :mod:`~qdgset.learn.trees` :class:`TreeEnsemble`, the boosted trees as checked arrays (a model file
  holds no pickle: loading one runs no code).
"""

from __future__ import annotations

from qdgset.util import lazy_exports

_EXPORTS = {
    "FeatureSpec": "features",
    "GraspFeaturizer": "features",
    "view_areas": "features",
    "grasp_features": "views",
    "GraspModel": "model",
    "load_model": "model",
    "convert_pickled_model": "model",
    "fit": "model",
    "TreeEnsemble": "trees",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
