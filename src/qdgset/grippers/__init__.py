"""Grippers: the hand models, their frames and the poses built from them (docs/conventions.md).

One gripper today, the Franka Emika Panda hand in ACRONYM's frame: origin at the hand base, ``+z``
the approach direction, the fingers closing along ``±x``. Nothing here imports a layer above
:mod:`qdgset.objects` (docs/api.md, "Layers").

Quick use::

    from qdgset.grippers import panda, grasp_pose, demo_poses

    T = grasp_pose(tcp=[0, 0, 0.05], approach=[0, 0, -1], closing=[1, 0, 0])  # T_object_gripper
    panda.TCP_Z, panda.FINGERTIP_Z, panda.MAX_OPENING                          # 0.1034, 0.1122, 0.08 m
    geo = panda.hand_geometry()                     # convex hulls of hand and fingers, gripper frame

Modules:

- :mod:`~qdgset.grippers.panda` the Panda hand: offsets, masses, collision hulls, :func:`grasp_pose`;
- :mod:`~qdgset.grippers.sampling` :func:`demo_poses`, poses scattered around a mesh for demos,
  benchmarks and tests (the search's samplers are in :mod:`qdgset.search.baselines`).
"""

from __future__ import annotations

from qdgset.util import lazy_exports

_EXPORTS = {
    "grasp_pose": "panda",
    "finger_points": "panda",
    "hand_geometry": "panda",
    "HandGeometry": "panda",
    "demo_poses": "sampling",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
