"""Sim: the grasp trial. Compile one MuJoCo scene per object (the free-floating hand and the object),
judge batches of poses under a named, versioned protocol, re-try successes under domain
randomisation; PyBullet as an independent second opinion. Imports objects and grippers only
(docs/api.md, "Layers"); what a trial does and why is in docs/protocols.md.

Quick use::

    from qdgset.objects import prepare_object
    from qdgset.sim import Evaluator, get_protocol

    ev = Evaluator(prepare_object("mug.obj", mass=0.12))   # default protocol, compiled once
    res = ev.evaluate(poses, seed=0)                       # poses: (N,4,4) T_object_gripper
    res.success, res.robust, res.hold_estimate             # (N,) label arrays
    get_protocol("qdg-shake@1")                            # the paper's reference trial

Modules:

- :mod:`~qdgset.sim.protocol` :class:`Protocol` (every setting that changes a label), the registry;
- :mod:`~qdgset.sim.label` :class:`RobustRule`: the robust label (k of k, or the sequential Bayesian
  test of qdg-shake@4), hold estimates and their lower bounds, an object's own prior;
- :mod:`~qdgset.sim.scene` the MJCF of one object and the hand, compiled once per object;
- :mod:`~qdgset.sim.collision` a vectorised, conservative pre-screen of the penetration query;
- :mod:`~qdgset.sim.poses` pose checks, grasp keys, the object's state for a pose, slip at the pads;
- :mod:`~qdgset.sim.results` :class:`TrialResults` and how labels combine nominal trials and re-trials;
- :mod:`~qdgset.sim.engine` :class:`TrialEngine`, the contract both engines implement (what the search
  and the pipeline may call), and the routing of MuJoCo's warnings;
- :mod:`~qdgset.sim.trial` :class:`Evaluator`: batched, deterministic trials with ``mujoco.rollout``;
- :mod:`~qdgset.sim.randomise` re-trial noise drawn per (seed, grasp, re-trial);
- :mod:`~qdgset.sim.hand_trial` :class:`HandEvaluator`, the ``qdg-hand`` trial of a multi-finger hand;
- :mod:`~qdgset.sim.engines` :func:`make_engine`: the engine of any gripper or hand, so that callers
  never branch on the kind;
- :mod:`~qdgset.sim.pybullet_engine` :class:`PyBulletEvaluator`, the same trial on PyBullet;
- :mod:`~qdgset.sim.metrics` confusion counts and Cohen's kappa between two label sets.

The names below are imported from their modules on first use.
"""

from __future__ import annotations

from qdgset.util import lazy_exports

_EXPORTS = {
    "Protocol": "protocol",
    "PROTOCOLS": "protocol",
    "DEFAULT_PROTOCOL": "protocol",
    "get_protocol": "protocol",
    "with_label": "protocol",
    "RobustRule": "label",
    "fit_prior": "label",
    "Scene": "scene",
    "build_scene": "scene",
    "PenetrationScreen": "collision",
    "Evaluator": "trial",
    "HandEvaluator": "hand_trial",
    "make_engine": "engines",
    "is_hand": "engines",
    "TrialEngine": "engine",
    "TrialResults": "results",
    "combine_results": "results",
    "check_poses": "poses",
    "dr_perturbations": "randomise",
    "PyBulletEvaluator": "pybullet_engine",
    "agreement": "pybullet_engine",
    "confusion": "metrics",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
