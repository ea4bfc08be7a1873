"""Compile the static MuJoCo scene of one object and a free-floating gripper (once per object and gripper).

World frame = gripper frame ``G`` at the start of a trial: the hand sits at the origin and is driven
by stiff position servos (spring + implicitly integrated damping + velocity feed-forward; the Euler
integrator folds joint damping into the constraint solve, so contact friction sees the same hand
motion the servo produces — implicit actuator damping under ``implicitfast`` does not, and a
grasped object then slides in its grip) along two joints, ``shake_z`` (slide along ``z``) and
``shake_rx`` (hinge about ``x``); the object is a free body whose initial pose is
``inv(T_object_gripper)`` composed with the mesh-frame offsets. Per-trial state is only the object's
free-joint ``qpos``: the model is compiled once and every trial, query and re-trial reuses it.

Why an MJCF string and not ``mujoco.MjSpec``: a builder on MuJoCo's model-editing API was measured
against this string on a box and the YCB mug, for the three grippers under qdg-shake@1 and @3 (36
compiled models, every ``MjModel`` field). Passing the computed doubles straight to the API moves
actuator gains, damping, inertias and mesh vertices by up to ~1e-8 relative (3.5e-6 for vertices),
which changes the convex hulls MuJoCo builds and a few labels; only a builder that first rounds
every value as this string prints it is bit-identical, and it is no shorter. ``MjSpec.to_xml()``
also keeps 6 significant digits, so the string stays the one description of the simulated model
(``tests/grippers/test_panda_unchanged.py`` pins it).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np

from qdgset.grippers.spec import GripperSpec, panda_spec
from qdgset.grippers.panda import box_inertia
from qdgset.objects.prepare import PreparedObject
from qdgset.sim.protocol import Protocol


@dataclass
class Scene:
    """A compiled model and the indices trials need."""

    model: mujoco.MjModel
    object_body: int
    object_qpos: slice  # 7 entries: position (3), quaternion wxyz (4)
    object_geoms: np.ndarray
    hand_geoms: np.ndarray
    left_geoms: np.ndarray
    right_geoms: np.ndarray
    act_z: int
    act_z_ff: int
    act_rx: int
    act_rx_ff: int
    act_width: int
    object_friction: float
    object_mass: float
    query_model: mujoco.MjModel  # the same scene plus the finger-sweep geoms, for collision queries only
    query_object_geoms: np.ndarray
    query_sweep_geoms: np.ndarray
    check_model: mujoco.MjModel  # the same scene with the hand's margins at contact_dist, for touch checks only
    hand_body: int


def _fmt(a: np.ndarray) -> str:
    return " ".join(f"{x:.9g}" for x in np.asarray(a, dtype=float).ravel())


def _inertia_attr(inertia: np.ndarray) -> str:
    i = inertia
    return _fmt([i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])


def sweep_hulls(gripper: GripperSpec | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (gripper frame) of the volumes each finger sweeps while closing from open to shut."""
    gs = gripper or panda_spec()
    g = gs.geometry
    if gs.linkage:  # the pads move on an arc: the hull of 17 poses along it (sagitta ≪ contact_dist)
        poses = [gs.fingers_at(q) for q in np.linspace(0.0, gs.max_finger, 17)]
        return np.concatenate([a for a, _ in poses]), np.concatenate([b for _, b in poses])
    z = np.array([0.0, 0.0, gs.finger_joint_z])
    left = np.concatenate([g.finger_left + z, g.finger_left + z + [gs.max_finger, 0, 0]])
    right = np.concatenate([g.finger_right + z, g.finger_right + z - [gs.max_finger, 0, 0]])
    return left, right


def _linkage_bodies(gs: GripperSpec, p: Protocol, force: float, fing_i: np.ndarray) -> tuple[list[str], str, str]:
    """(mesh assets, finger bodies, equalities) of a parallel-linkage hand: per side a knuckle body
    turning on a hinge about ``±y`` at the pivot (the crank; the actuated joint ``finger_*``) and
    the finger body on its end, whose hinge ``distal_*`` is tied to ``-finger_*`` so that the pad
    keeps its orientation. Joint damping gives the pads the closing speed; the tendon ``width``
    (coefficient = crank length) turns the motor's force into pad force."""
    speed = gs.speed(p)
    c = gs.crank
    damping = 2.0 * force * c * c / speed
    arm = p.finger_armature * c * c
    ki = box_inertia(max(gs.knuckle_mass, 1e-3), np.array([0.01, 0.01, c]))
    assets, bodies = [], []
    for (name, axis), (pivot, c0, local, knuckle) in zip((("left", "0 1 0"), ("right", "0 -1 0")), gs.linkage_sides()):
        assets.append(f'<mesh name="finger_{name}" vertex="{_fmt(local)}"/>')
        kgeom = ""
        if knuckle is not None:
            assets.append(f'<mesh name="knuckle_{name}" vertex="{_fmt(knuckle)}"/>')
            kgeom = f'<geom name="knuckle_{name}" type="mesh" mesh="knuckle_{name}" class="hand"/>'
        com = 0.5 * (local.max(0) + local.min(0))
        bodies.append(f"""
        <body name="knuckle_{name}" pos="{_fmt(pivot)}">
          <joint name="finger_{name}" type="hinge" axis="{axis}" range="0 {gs.max_finger:.9g}" armature="{arm:.9g}" damping="{damping:.9g}"/>
          <inertial pos="{_fmt(0.5 * c0)}" mass="{max(gs.knuckle_mass, 1e-3):.9g}" diaginertia="{_fmt(ki)}"/>
          {kgeom}
          <body name="finger_{name}" pos="{_fmt(c0)}">
            <joint name="distal_{name}" type="hinge" axis="{axis}" armature="{arm:.9g}"/>
            <inertial pos="{_fmt(com)}" mass="{gs.finger_mass:.9g}" diaginertia="{_fmt(fing_i)}"/>
            <geom name="finger_{name}" type="mesh" mesh="finger_{name}" class="hand"/>
          </body>
        </body>""")
    eq = ('<joint joint1="distal_left" joint2="finger_left" polycoef="0 -1 0 0 0" solref="0.005 1"/>'
          '<joint joint1="distal_right" joint2="finger_right" polycoef="0 -1 0 0 0" solref="0.005 1"/>')
    return assets, "".join(bodies), eq


def scene_xml(obj: PreparedObject, protocol: Protocol, *, sweep: bool = False, gripper: GripperSpec | None = None) -> str:
    """The MJCF text of the scene (object parts and hand hulls inline, no files needed).

    ``sweep`` adds, for the collision query only, two contact-only geoms covering the volumes the
    fingers sweep while closing: a pose whose object meets neither cannot be touched by a finger.
    ``gripper``: the hand (default the Panda); its force and speed are :meth:`GripperSpec.force`
    and :meth:`GripperSpec.speed` under ``protocol``.
    """
    gs = gripper or panda_spec()
    g = gs.geometry
    p = protocol
    hand_ext = g.hand.max(0) - g.hand.min(0)
    hand_i = box_inertia(gs.hand_mass, hand_ext)
    fing_ext = g.finger_left.max(0) - g.finger_left.min(0)
    fing_i = box_inertia(gs.finger_mass, fing_ext)
    hand_z_mass = gs.hand_mass + 2 * gs.finger_mass
    force = gs.force(p)
    kv_z = 2.0 * p.hand_damping_ratio * np.sqrt(p.hand_kp * hand_z_mass)
    rot_inertia = hand_i[0] + hand_z_mass * 0.06**2
    kp_rx = p.hand_kp * rot_inertia / hand_z_mass
    kv_rx = 2.0 * p.hand_damping_ratio * np.sqrt(kp_rx * rot_inertia)
    mu = obj.friction
    finger_damping = force / (0.5 * gs.speed(p))
    assets = [f'<mesh name="hand" vertex="{_fmt(g.hand)}"/>']
    if gs.linkage:
        link_assets, fingers_xml, link_eq = _linkage_bodies(gs, p, force, fing_i)
        assets += link_assets
        coef = f"{gs.crank:.9g}"
    else:
        assets += [
            f'<mesh name="finger_left" vertex="{_fmt(g.finger_left)}"/>',
            f'<mesh name="finger_right" vertex="{_fmt(g.finger_right)}"/>',
        ]
        link_eq, coef = "", "1"
    sweep_geoms = ""
    if sweep:
        sl, sr = sweep_hulls(gs)
        assets.append(f'<mesh name="sweep_left" vertex="{_fmt(sl)}"/>')
        assets.append(f'<mesh name="sweep_right" vertex="{_fmt(sr)}"/>')
        sweep_geoms = (
            f'<geom name="sweep_left" type="mesh" mesh="sweep_left" contype="1" conaffinity="0" mass="0" margin="{p.contact_dist}" gap="0"/>'
            f'<geom name="sweep_right" type="mesh" mesh="sweep_right" contype="1" conaffinity="0" mass="0" margin="{p.contact_dist}" gap="0"/>'
        )
    obj_geoms = []
    for k, part in enumerate(obj.parts):
        assets.append(f'<mesh name="part{k}" vertex="{_fmt(part)}"/>')
        obj_geoms.append(
            f'<geom name="obj{k}" type="mesh" mesh="part{k}" class="object"/>'
        )
    z_hand_com = 0.5 * (g.hand.max(0)[2] + g.hand.min(0)[2])
    pad_com = 0.5 * (g.finger_left.max(0) + g.finger_left.min(0))
    pad_com_r = 0.5 * (g.finger_right.max(0) + g.finger_right.min(0))
    if not gs.linkage:
        fingers_xml = f"""<body name="finger_left" pos="0 0 {gs.finger_joint_z}">
          <joint name="finger_left" type="slide" axis="1 0 0" range="0 {gs.max_finger}" armature="{p.finger_armature}" damping="{finger_damping:.9g}"/>
          <inertial pos="{_fmt(pad_com)}" mass="{gs.finger_mass}" diaginertia="{_fmt(fing_i)}"/>
          <geom name="finger_left" type="mesh" mesh="finger_left" class="hand"/>
        </body>
        <body name="finger_right" pos="0 0 {gs.finger_joint_z}">
          <joint name="finger_right" type="slide" axis="-1 0 0" range="0 {gs.max_finger}" armature="{p.finger_armature}" damping="{finger_damping:.9g}"/>
          <inertial pos="{_fmt(pad_com_r)}" mass="{gs.finger_mass}" diaginertia="{_fmt(fing_i)}"/>
          <geom name="finger_right" type="mesh" mesh="finger_right" class="hand"/>
        </body>"""
    return f"""
<mujoco model="qdgset-{obj.name}-{gs.name}">
  <compiler angle="radian" inertiafromgeom="false" boundmass="1e-6" boundinertia="1e-9"/>
  <option timestep="{p.timestep}" gravity="0 0 0" integrator="Euler" cone="{p.cone}" impratio="{p.impratio}"
          iterations="{p.solver_iterations}" tolerance="{p.solver_tolerance:.9g}" ccd_iterations="{p.ccd_iterations}"
          noslip_iterations="{p.noslip_iterations}">
    <flag warmstart="enable"{' multiccd="enable"' if p.multiccd else ''}/>
  </option>
  <size memory="8M"/>
  <default>
    <geom solref="{p.solref_timeconst} {p.solref_dampratio}" solimp="{p.solimp_dmin} {p.solimp_dmax} 0.001 0.5 2"/>
    <default class="hand">
      <geom contype="1" conaffinity="2" condim="4" margin="{p.solver_margin}" gap="{p.solver_margin}" friction="1 {p.torsional_friction} {p.rolling_friction}" rgba="0.9 0.9 0.9 1"/>
    </default>
    <default class="object">
      <geom contype="2" conaffinity="1" condim="4" priority="1"
            friction="{mu:.9g} {p.torsional_friction} {p.rolling_friction}" rgba="0.8 0.4 0.2 1"/>
    </default>
  </default>
  <asset>
    {chr(10).join(assets)}
  </asset>
  <worldbody>
    <body name="hand_z">
      <joint name="shake_z" type="slide" axis="0 0 1" armature="0.01" damping="{kv_z:.9g}"/>
      <inertial pos="0 0 0" mass="1e-3" diaginertia="1e-6 1e-6 1e-6"/>
      <body name="hand">
        <joint name="shake_rx" type="hinge" axis="1 0 0" pos="0 0 {p.rotation_pivot_z}" armature="0.001" damping="{kv_rx:.9g}"/>
        <inertial pos="0 0 {z_hand_com:.6g}" mass="{gs.hand_mass}" diaginertia="{_fmt(hand_i)}"/>
        <geom name="hand" type="mesh" mesh="hand" class="hand"/>
        {sweep_geoms}
        {fingers_xml}
      </body>
    </body>
    <body name="object">
      <freejoint name="object"/>
      <inertial pos="{_fmt(obj.com)}" mass="{obj.mass:.9g}" fullinertia="{_inertia_attr(obj.inertia)}"/>
      {chr(10).join(obj_geoms)}
    </body>
  </worldbody>
  <tendon>
    <fixed name="width"><joint joint="finger_left" coef="{coef}"/><joint joint="finger_right" coef="{coef}"/></fixed>
  </tendon>
  <equality>
    <joint joint1="finger_left" joint2="finger_right" polycoef="0 1 0 0 0" solref="0.005 1"/>{link_eq}
  </equality>
  <actuator>
    <!-- Hand servos: a stiff spring to the reference position plus a feed-forward of c·v_ref that
         cancels the joint's own (implicitly integrated) damping c·v while tracking. -->
    <position name="shake_z" joint="shake_z" kp="{p.hand_kp:.9g}"/>
    <motor name="shake_z_ff" joint="shake_z" gear="{kv_z:.9g}"/>
    <position name="shake_rx" joint="shake_rx" kp="{kp_rx:.9g}"/>
    <motor name="shake_rx_ff" joint="shake_rx" gear="{kv_rx:.9g}"/>
    <!-- Closing motor on the opening width: constant force, limited to the grasp force; the
         fingers' joint damping bounds the closing speed to grasp_force / finger_damping. -->
    <motor name="width" tendon="width" forcelimited="true" forcerange="{-force:.9g} {force:.9g}"/>
  </actuator>
</mujoco>
"""


def build_scene(obj: PreparedObject, protocol: Protocol, gripper: GripperSpec | None = None) -> Scene:
    """Compile the scene for ``obj`` under ``protocol`` with ``gripper`` (default the Panda)."""
    model = mujoco.MjModel.from_xml_string(scene_xml(obj, protocol, gripper=gripper))
    query = mujoco.MjModel.from_xml_string(scene_xml(obj, protocol, sweep=True, gripper=gripper))
    assert query.nq == model.nq
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")
    jnt = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "object")
    adr = int(model.jnt_qposadr[jnt])

    def geoms_of(name: str) -> np.ndarray:
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        return np.flatnonzero(model.geom_bodyid == b)

    hand_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "hand")
    # A linkage's knuckles count as hand (their contacts are not finger touch).
    knuckles = [b for b in (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in ("knuckle_left", "knuckle_right")) if b >= 0]
    hand_geoms = np.flatnonzero(np.isin(model.geom_bodyid, [hand_body, *knuckles]))
    # Touch checks see contacts up to contact_dist; the simulated model's margins (solver_margin)
    # decide where forces act. A copy that differs only in the hand's margins keeps the two apart.
    check = copy.copy(model)
    hand_all = np.flatnonzero(np.isin(model.geom_bodyid, [
        hand_body, *knuckles,
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "finger_left"),
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "finger_right"),
    ]))
    check.geom_margin[:] = 0.0
    check.geom_margin[hand_all] = protocol.contact_dist
    check.geom_gap[:] = 0.0
    return Scene(
        model=model,
        object_body=body,
        object_qpos=slice(adr, adr + 7),
        object_geoms=geoms_of("object"),
        hand_geoms=hand_geoms,
        left_geoms=geoms_of("finger_left"),
        right_geoms=geoms_of("finger_right"),
        act_z=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "shake_z"),
        act_z_ff=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "shake_z_ff"),
        act_rx=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "shake_rx"),
        act_rx_ff=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "shake_rx_ff"),
        act_width=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "width"),
        object_friction=obj.friction,
        object_mass=obj.mass,
        query_model=query,
        query_object_geoms=np.flatnonzero(query.geom_bodyid == body),
        query_sweep_geoms=np.array(
            [mujoco.mj_name2id(query, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("sweep_left", "sweep_right")]
        ),
        check_model=check,
        hand_body=hand_body,
    )
