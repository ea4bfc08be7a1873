"""Grippers: the hand models, their frames and the poses built from them (docs/conventions.md,
docs/grippers.md).

A gripper is data, a :class:`~qdgset.grippers.spec.GripperSpec`: the Franka Emika Panda hand in
ACRONYM's frame (the default; origin at the hand base, ``+z`` the approach direction, the fingers
closing along ``±x``), the built-in WSG-50 and xArm, or a user's URDF/MJCF/xacro + YAML. Nothing here
imports a layer above :mod:`qdgset.objects` (docs/api.md, "Layers").

Quick use::

    from qdgset.grippers import panda, grasp_pose, demo_poses, load_gripper

    T = grasp_pose(tcp=[0, 0, 0.05], approach=[0, 0, -1], closing=[1, 0, 0])  # T_object_gripper
    panda.TCP_Z, panda.FINGERTIP_Z, panda.MAX_OPENING                          # 0.1034, 0.1122, 0.08 m
    geo = panda.hand_geometry()                     # convex hulls of hand and fingers, gripper frame
    g = load_gripper("wsg50")                       # or "xarm", or "my_gripper.yaml" (docs/grippers.md)
    g.max_opening, g.tcp_z, g.grasp_pose([0, 0, 0.05], [0, 0, -1], [1, 0, 0])

Modules:

- :mod:`~qdgset.grippers.spec` :class:`GripperSpec` and the Panda's spec, :func:`panda_spec`;
- :mod:`~qdgset.grippers.load` :func:`load_gripper` (a built-in name or a spec file), the built-ins;
- :mod:`~qdgset.grippers.ros` ROS description packages: ``package.xml``, ``package://`` URLs, xacro;
- :mod:`~qdgset.grippers.retarget` :func:`map_poses`, one gripper's grasps as another's poses;
- :mod:`~qdgset.grippers.panda` the Panda hand: offsets, masses, collision hulls, :func:`grasp_pose`;
- :mod:`~qdgset.grippers.hand` :class:`HandSpec`, :func:`load_hand`: a multi-finger hand from its
  publisher's MJCF, URDF or xacro package and a YAML (docs/grippers.md, "Hands");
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
    "GripperSpec": "spec",
    "panda_spec": "spec",
    "load_gripper": "load",
    "gripper_names": "load",
    "map_poses": "retarget",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
