"""Grasp trials for multi-finger hands in MuJoCo: the ``qdg-hand@1`` protocol (docs/protocols.md, "Hands").

Usage::

    hand = load_hand("examples/hands/allegro_right.yaml")
    ev = HandEvaluator(prepare_object(trimesh.creation.icosphere(radius=0.035), mass=0.1), hand)
    res = ev.evaluate(poses, synergy=np.zeros(len(poses), int), seed=0, dr_trials=0)
    res.valid, res.touched, res.success, res.fitness, res.q_grasp

A trial, per pose ``T_object_handframe`` (the object in the hand's grasp frame ``G``; the world of
the scene is ``G`` at the start of the trial):

1. invalid: the hand at its pre-shape penetrates the object deeper than ``penetration_tol``
   (a collision query, no stepping);
2. closing: the synergy's joints get their closed targets under force-limited position actuators
   (each joint's force limit from the hand YAML; joint damping ``effort / close_speed`` bounds the
   free speed), checked every ``close_check`` until every joint rests (or ``close_time``), then
   ``settle_time``; no gravity;
3. success = at least two fingers of an opposing pair (the thumb and another finger; any two
   fingers of a hand without a thumb) touch the object (within ``contact_dist``) from opposite
   sides: the mean contact normals of the two fingers, projected on the hand's x-y plane (the
   approach axis left out), point against each other (dot < 0);
4. gravity on the object (in the object frame, as qdg-shake@3) and the two shakes of
   qdg-shake@3: ±2.08 cm along approach in 0.25 s, then ±15.6° about the hand's x axis in 0.25 s,
   4 checks each; held = still a success at every check; fitness = shakes survived (0, 1, 2);
5. randomised re-trials of each success (object pose noise about its centre of mass, friction
   and mass factors, drawn per (seed, pose key, re-trial index) as :mod:`qdgset.sim.randomise`).

The hand's root (palm) is driven like the free-floating Panda: two stiff position servos, a slide
along ``z`` and a hinge about ``x``. Hand geoms do not collide with each other (only with the
object). Deterministic: every trial starts from a state built only from its pose, synergy and
noise, with a zero warm-start, on a model compiled once.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field, fields

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from qdgset.errors import ConfigError
from qdgset.grippers.hand import HandSpec, full_qpos, load_hand
from qdgset.objects.prepare import PreparedObject
from qdgset.sim.label import RobustRule
from qdgset.sim.poses import check_poses, mat2quat, object_qpos, object_weights, pose_keys
from qdgset.sim.protocol import _LABEL_KEYS, QDG_SHAKE_3, QDG_SHAKE_4, Protocol
from qdgset.sim.randomise import dr_perturbations
from qdgset.sim.results import TrialResults, blank_outcomes, with_retrials

_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
_CTRL_FORCE = int(mujoco.mjtState.mjSTATE_CTRL) | int(mujoco.mjtState.mjSTATE_XFRC_APPLIED)
PREFIX = "hand/"


@dataclass(frozen=True)
class HandProtocol(Protocol):
    """qdg-shake@3's contact, gravity, shake and randomisation settings plus the hand's drive.

    ``close_speed`` here is a joint speed (rad/s): each joint's damping is ``effort / close_speed``.
    ``servo_band`` (rad): the position error at which a joint's actuator reaches its force limit
    (kp = effort / servo_band). ``joint_armature`` (kg·m²): reflected rotor inertia per hand joint.
    ``rest_speed`` (rad/s): closing ends once every hand joint moves slower than this.
    """

    joint_armature: float = 0.001
    servo_band: float = 0.05
    rest_speed: float = 0.05


def _hand_protocol(**changes) -> HandProtocol:
    base = {f.name: getattr(QDG_SHAKE_3, f.name) for f in fields(Protocol)}
    base.update(name="qdg-hand", version=1, close_speed=4.0, close_time=1.0, settle_time=0.02, close_check=0.01,
                approach_gap=0.0, hold_time=0.0)
    base.update(changes)
    return HandProtocol(**base)


#: qdg-hand@1: qdg-shake@3's physics and shakes, closing by synergy (docs/protocols.md, "Hands");
#: robust = k of k re-trials held (k = the engine's ``robust_k``), as qdg-shake@3.
QDG_HAND_1 = _hand_protocol()
#: qdg-hand@2: @1's trial, bit for bit, with qdg-shake@4's robust label (the sequential Bayesian
#: test: P(hold probability >= 0.8 | re-trials) >= 0.9, the same prior, cap and futility bound).
QDG_HAND_2 = QDG_HAND_1.with_(version=2, dr_trials=QDG_SHAKE_4.dr_trials,
                              **{k: getattr(QDG_SHAKE_4, k) for k in _LABEL_KEYS})
HAND_PROTOCOLS: dict[str, HandProtocol] = {p.id: p for p in (QDG_HAND_1, QDG_HAND_2)}
DEFAULT_HAND_PROTOCOL = QDG_HAND_2.id


def get_hand_protocol(name: str | HandProtocol) -> HandProtocol:
    """A hand protocol by ``name@version`` (or a bare name: its latest version)."""
    if isinstance(name, HandProtocol):
        return name
    key = str(name) if "@" in str(name) else max((k for k in HAND_PROTOCOLS if k.split("@")[0] == str(name)), default=str(name))
    if key not in HAND_PROTOCOLS:
        raise ConfigError(f"unknown hand protocol {name!r}; known: {', '.join(HAND_PROTOCOLS)}")
    return HAND_PROTOCOLS[key]


def hand_protocol_for(protocol: str | HandProtocol, p0: float | None = None, confidence: float | None = None) -> HandProtocol:
    """The hand protocol a command runs: ``protocol`` when it names a hand protocol, the default
    hand protocol for a ``qdg-shake`` name (the commands' default: a hand has no shake protocol);
    ``p0`` / ``confidence`` change the sequential robust label as :func:`qdgset.sim.protocol.with_label`."""
    if isinstance(protocol, HandProtocol):
        proto = protocol
    elif str(protocol).split("@")[0] in ("qdg-shake", "qdg-shake-fine", "qdg-shake-fast"):
        proto = get_hand_protocol(DEFAULT_HAND_PROTOCOL)
    else:
        proto = get_hand_protocol(protocol)
    if p0 is None and confidence is None:
        return proto
    if proto.robust_rule == "k-of-k":
        raise ConfigError(f"protocol {proto.id} labels robust by k of k: --p0 and --confidence need a sequential label ({DEFAULT_HAND_PROTOCOL})")
    for name, v in (("--p0", p0), ("--confidence", confidence)):
        if v is not None and not (0.0 < float(v) < 1.0):
            raise ConfigError(f"{name} must lie strictly between 0 and 1, got {v}")
    changes = {"robust_p0": float(p0)} if p0 is not None else {}
    if confidence is not None:
        changes["robust_confidence"] = float(confidence)
    return proto.with_(**changes).validate()


@dataclass
class HandResults(TrialResults):
    """The label columns of :class:`~qdgset.sim.results.TrialResults` plus, per grasp, its synergy
    index and joint vectors (N, n_joints; the hand's actuated joints in :attr:`HandSpec.joints`
    order, rad): ``q_pregrasp`` the pre-shape (open), ``q_grasp`` where the joints came to rest
    after closing (the pre-shape where nothing was simulated), ``q_squeeze`` the commanded targets."""

    synergy: np.ndarray | None = None
    q_pregrasp: np.ndarray | None = None
    q_grasp: np.ndarray | None = None
    q_squeeze: np.ndarray | None = None


def _stable(before: np.ndarray, after: np.ndarray, nsteps: int, dt: float) -> np.ndarray:
    """False where MuJoCo reset a diverging rollout (its time fell short)."""
    return after[:, 0] >= before[:, 0] + (nsteps - 0.5) * dt


def _shake_profile(p: Protocol) -> tuple[np.ndarray, np.ndarray]:
    """qdg-shake's shake: out to +1 and back, to -1 and back (cosine), and its time derivative."""
    t = (np.arange(p.shake_steps) + 1) * p.timestep
    phase = np.clip(t / p.shake_time, 0.0, 1.0)
    sign = np.where(phase <= 0.5, 1.0, -1.0)
    return (0.5 * (1.0 - np.cos(4.0 * np.pi * phase)) * sign,
            0.5 * 4.0 * np.pi / p.shake_time * np.sin(4.0 * np.pi * phase) * sign)


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, float).ravel())
    return q


def final_states(model: mujoco.MjModel, datas: list, runner, states: np.ndarray, control: np.ndarray, *, chunk: int,
                 body: int, force: np.ndarray | None = None, models=None) -> np.ndarray:
    """The full-physics state (n, nstate) after ``control`` (n, nstep, nu) from each of ``states``
    (n, nstate), ``chunk`` rows per ``mujoco.rollout`` call (``runner``'s threads where given, else
    ``datas[0]``), warm starts zeroed; ``force`` (n,3) N held on ``body``'s centre of mass
    (world frame) throughout; ``models``: one model per row (default ``model`` for all)."""
    n = len(states)
    out = np.empty((n, states.shape[1]))
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        m = model if models is None else list(models[a:b])
        ctrl = control[a:b]
        kw = {}
        if force is not None:
            xfrc = np.zeros((b - a, ctrl.shape[1], model.nbody, 6))
            xfrc[:, :, body, :3] = force[a:b, None, :]
            ctrl = np.concatenate([ctrl, xfrc.reshape(b - a, ctrl.shape[1], -1)], axis=2)
            kw["control_spec"] = _CTRL_FORCE
        warm = np.zeros((b - a, model.nv))
        if runner is not None:
            st, _ = runner.rollout(m, datas, states[a:b], ctrl, initial_warmstart=warm, **kw)
        else:
            st, _ = mj_rollout.rollout(m, datas[0], states[a:b], ctrl, initial_warmstart=warm, **kw)
        out[a:b] = st[:, -1]
    return out


def build_hand_model(obj: PreparedObject, hand: HandSpec, p: HandProtocol) -> mujoco.MjModel:
    """The scene: the hand (root driven along ``z`` and about ``x``) and the object as a free body."""
    s = mujoco.MjSpec()
    s.modelname = f"qdgset-{obj.name}-{hand.name}"
    o = s.option
    o.timestep = p.timestep
    o.gravity = [0.0, 0.0, 0.0]
    o.integrator = mujoco.mjtIntegrator.mjINT_EULER
    o.cone = mujoco.mjtCone.mjCONE_ELLIPTIC if p.cone == "elliptic" else mujoco.mjtCone.mjCONE_PYRAMIDAL
    o.impratio = p.impratio
    o.iterations = p.solver_iterations
    o.tolerance = p.solver_tolerance
    o.ccd_iterations = p.ccd_iterations
    o.noslip_iterations = p.noslip_iterations
    if p.multiccd:  # multi-point convex contacts (a disable bit in MuJoCo 4)
        o.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_MULTICCD)
    s.compiler.boundmass = 1e-6
    s.compiler.boundinertia = 1e-9
    s.memory = 16 << 20
    solref = [p.solref_timeconst, p.solref_dampratio]
    solimp = [p.solimp_dmin, p.solimp_dmax, 0.001, 0.5, 2.0]
    # Root servos, as the Panda's (qdgset.sim.scene): stiff springs, damping folded into the solve.
    m = hand.mass
    kv_z = 2.0 * p.hand_damping_ratio * np.sqrt(p.hand_kp * m)
    rot_inertia = m * 0.08**2
    kp_rx = p.hand_kp * rot_inertia / m
    kv_rx = 2.0 * p.hand_damping_ratio * np.sqrt(kp_rx * rot_inertia)
    hz = s.worldbody.add_body(name="hand_z", mass=1e-3, inertia=[1e-6] * 3, explicitinertial=True)
    hz.add_joint(name="shake_z", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1], armature=0.01, damping=[kv_z, 0, 0])
    hr = hz.add_body(name="hand_rx", mass=1e-3, inertia=[1e-6] * 3, explicitinertial=True)
    hr.add_joint(name="shake_rx", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[1, 0, 0], pos=[0, 0, p.rotation_pivot_z],
                 armature=0.001, damping=[kv_rx, 0, 0])
    hs = hand.mjspec()
    for name in ("impratio", "integrator", "cone", "timestep", "iterations", "tolerance", "noslip_iterations",
                 "ccd_iterations", "disableflags", "enableflags", "gravity"):
        setattr(hs.option, name, getattr(o, name))  # the scene's options (a model's own would conflict)
    eff = dict(zip(hand.joints, hand.effort))
    for g in hs.geoms:
        g.contype, g.conaffinity, g.condim, g.priority = 1, 2, 4, 0
        g.margin = g.gap = p.solver_margin
        g.solref, g.solimp = solref, solimp
        g.friction = [1.0, p.torsional_friction, p.rolling_friction]
    for j in hs.joints:
        j.armature = p.joint_armature
        j.frictionloss = 0.0
        j.damping = [float(eff.get(j.name, np.mean(hand.effort))) / p.close_speed, 0.0, 0.0]
    for e in hs.equalities:
        e.solref = [0.005, 1.0]
    T = hand.T_G_palm
    fr = hr.add_frame(pos=T[:3, 3], quat=_quat(T[:3, :3]))
    fr.attach_body(hs.body(hand.palm), PREFIX, "")
    ob = s.worldbody.add_body(name="object", mass=obj.mass, ipos=obj.com, explicitinertial=True,
                              fullinertia=[obj.inertia[0, 0], obj.inertia[1, 1], obj.inertia[2, 2],
                                           obj.inertia[0, 1], obj.inertia[0, 2], obj.inertia[1, 2]])
    ob.add_freejoint(name="object")
    for k, part in enumerate(obj.parts):
        s.add_mesh(name=f"part{k}", uservert=np.asarray(part, float).ravel())
        ob.add_geom(name=f"obj{k}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"part{k}", contype=2, conaffinity=1,
                    condim=4, priority=1, friction=[obj.friction, p.torsional_friction, p.rolling_friction],
                    solref=solref, solimp=solimp, margin=0.0, gap=0.0)
    for name, kp, kv in (("shake_z", p.hand_kp, kv_z), ("shake_rx", kp_rx, kv_rx)):
        a = s.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=kp)
        s.add_actuator(name=name + "_ff", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT, gear=[kv, 0, 0, 0, 0, 0])
    for j, e in zip(hand.joints, hand.effort):
        a = s.add_actuator(name=PREFIX + j, target=PREFIX + j, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=float(e) / p.servo_band)
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.forcerange = [-float(e), float(e)]
    try:
        return s.compile()
    except Exception as exc:
        raise ConfigError(f"hand {hand.name} with object {obj.name}: MuJoCo cannot compile the scene "
                          f"({str(exc).strip().splitlines()[0]})") from None


class HandEvaluator:
    """Judges hand grasps on one object under one hand protocol (compile once, evaluate many batches)."""

    def __init__(self, obj: PreparedObject, hand: HandSpec | str, protocol: str | HandProtocol = DEFAULT_HAND_PROTOCOL,
                 *, threads: int = 1, chunk: int = 128, robust_k: int = 3) -> None:
        if threads < 1:
            raise ConfigError(f"threads must be ≥ 1, got {threads}")
        self.obj = obj
        self.hand = hand if isinstance(hand, HandSpec) else load_hand(hand)
        #: the engine contract's name for the hand (qdgset.sim.engine.TrialEngine)
        self.gripper = self.hand
        self.robust_k = int(robust_k)
        self.protocol = get_hand_protocol(protocol).validate()
        #: each pose's hand configuration (synergy index, spread value), by pose key: see :meth:`assign`
        self._book: dict[int, tuple[int, float]] = {}
        self._rest: dict[int, np.ndarray] = {}  # where the joints came to rest, by pose key (last nominal trial)
        self._rest_T: dict[int, np.ndarray] = {}  # T_object_G where the object came to rest in the closed hand, by pose key
        self._spread = None if self.hand.spread is None else self.hand.joints.index(self.hand.spread)
        self.threads, self.chunk = int(threads), int(chunk)
        self.model = m = build_hand_model(obj, self.hand, self.protocol)
        J = mujoco.mjtObj.mjOBJ_JOINT
        self.object_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
        adr = int(m.jnt_qposadr[mujoco.mj_name2id(m, J, "object")])
        self._obj_qpos = slice(adr, adr + 7)
        self._obj_geom = m.geom_bodyid == self.object_body
        # Which finger each geom belongs to (-1: palm, -2: object or other).
        self._finger = np.full(m.ngeom, -2, np.int64)
        body_finger = {}
        for k, f in enumerate(self.hand.fingers):
            for b in f.bodies:
                body_finger[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, PREFIX + b)] = k
        hand_bodies = [b for b in range(m.nbody) if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "").startswith(PREFIX)]
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            if b in hand_bodies:
                self._finger[g] = body_finger.get(b, -1)
        self._palm_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, PREFIX + self.hand.palm)
        names = [f.name for f in self.hand.fingers]
        self._pairs = np.array([(names.index(a), names.index(b)) for a, b in self.hand.opposition], np.int64)
        # Hand joints in the scene: qpos of the hand model maps joint by joint.
        hm = self.hand.model
        self._hand_qadr = np.array([m.jnt_qposadr[mujoco.mj_name2id(m, J, PREFIX + mujoco.mj_id2name(hm, J, j))]
                                    for j in range(hm.njnt)], np.int64)
        self._hand_dof = np.array([m.jnt_dofadr[mujoco.mj_name2id(m, J, PREFIX + mujoco.mj_id2name(hm, J, j))]
                                   for j in range(hm.njnt)], np.int64)
        self._act_qadr = np.array([m.jnt_qposadr[mujoco.mj_name2id(m, J, PREFIX + j)] for j in self.hand.joints], np.int64)
        A = mujoco.mjtObj.mjOBJ_ACTUATOR
        self._act = np.array([mujoco.mj_name2id(m, A, PREFIX + j) for j in self.hand.joints], np.int64)
        self._act_z, self._act_z_ff = (mujoco.mj_name2id(m, A, n) for n in ("shake_z", "shake_z_ff"))
        self._act_rx, self._act_rx_ff = (mujoco.mj_name2id(m, A, n) for n in ("shake_rx", "shake_rx_ff"))
        self._nstate = mujoco.mj_stateSize(m, _STATE)
        self.check_model = copy.copy(m)
        self.check_model.geom_margin[:] = 0.0
        self.check_model.geom_margin[self._finger >= -1] = self.protocol.contact_dist
        self.check_model.geom_gap[:] = 0.0
        self._check_data = mujoco.MjData(self.check_model)
        self._pen_model = copy.copy(m)
        self._pen_model.geom_margin[:] = 0.0
        self._pen_model.geom_gap[:] = 0.0
        self._pen_data = mujoco.MjData(self._pen_model)
        self._setconst_data = mujoco.MjData(m)
        self._pose_data = mujoco.MjData(m)
        self._datas = [mujoco.MjData(m) for _ in range(self.threads)]
        self._runner = mj_rollout.Rollout(nthread=self.threads) if self.threads > 1 else None
        self.unstable_rollouts = 0

    @property
    def label_rule(self) -> RobustRule:
        """The robust label's rule: the protocol's (k of k with k = ``robust_k`` under qdg-hand@1)."""
        return self.protocol.label_rule(self.robust_k)

    # ------------------------------------------------------------------ hand configurations
    def assign(self, poses: np.ndarray, synergy: np.ndarray, spread: np.ndarray | None = None) -> None:
        """Give each pose (T_object_handframe, N×4×4) its hand configuration: the synergy index and,
        for a hand with a spread joint, the spread value (rad; NaN or None: the pre-shape's).

        Keyed by the pose's bytes (:func:`~qdgset.sim.poses.pose_keys`, the key of its noise streams
        too); the first assignment of a pose wins, so a pose's labels always describe the
        configuration it was first given. The search's genome → pose decoding and the samplers call
        this (docs/method.md, "Hands in the search"); :meth:`evaluate` and :meth:`retrials` read it."""
        poses = check_poses(poses)
        n = len(poses)
        syn = self._synergy_array(synergy, n)
        sp = np.full(n, np.nan) if spread is None else np.broadcast_to(np.asarray(spread, float), (n,))
        for key, k, v in zip(pose_keys(poses).tolist(), syn.tolist(), sp.tolist()):
            self._book.setdefault(key, (int(k), float(v)))

    def assign_recorded(self, poses: np.ndarray, block: dict) -> None:
        """:meth:`assign` ``poses`` the configurations a grasp file recorded for them (its hand block,
        docs/file-format.md "Hands": ``synergy``; the spread from ``pregrasp_qpos``), by the
        file's synergy and joint names, which must be this hand's."""
        names = [s.name for s in self.hand.synergies]
        if list(block["synergy_names"]) != names or list(block["joint_names"]) != list(self.hand.joints):
            raise ConfigError(f"hand {self.hand.name}: the file's synergies or joints ({', '.join(block['synergy_names'])}) "
                              "are not this hand's: was the YAML edited since?")
        spread = None
        if self._spread is not None:
            spread = np.asarray(block["pregrasp_qpos"], float)[:, self._spread]
        self.assign(poses, np.asarray(block["synergy"], np.int64), spread)

    def configuration(self, poses: np.ndarray, strict: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(synergy (N,) int, spread (N,) rad, NaN = the pre-shape's) of poses given by :meth:`assign`;
        a pose never given one is a ConfigError (``strict``) or gets synergy -1."""
        keys = pose_keys(check_poses(poses)).tolist()
        missing = [i for i, k in enumerate(keys) if k not in self._book]
        if missing and not strict:
            rows = [self._book.get(k, (-1, np.nan)) for k in keys]
            return (np.array([r[0] for r in rows], np.int64).reshape(-1),
                    np.array([r[1] for r in rows], float).reshape(-1))
        if missing:
            raise ConfigError(f"hand {self.hand.name}: {len(missing)} poses have no synergy (first: index {missing[0]}); "
                              "give synergy= or assign() them first")
        rows = [self._book[k] for k in keys]
        return (np.array([r[0] for r in rows], np.int64).reshape(-1),
                np.array([r[1] for r in rows], float).reshape(-1))

    def _resolve(self, poses: np.ndarray, synergy, spread) -> tuple[np.ndarray, np.ndarray]:
        """(synergy, spread) per pose: given explicitly, else from :meth:`assign`."""
        n = len(poses)
        if synergy is None:
            return self.configuration(poses)
        sp = np.full(n, np.nan) if spread is None else np.broadcast_to(np.asarray(spread, float), (n,)).copy()
        return self._synergy_array(synergy, n), sp

    def pregrasp(self, spread: np.ndarray) -> np.ndarray:
        """(n, n_joints) open joint values: the pre-shape, with the spread joint at ``spread`` (NaN: kept)."""
        q = np.tile(self.hand.preshape, (len(spread), 1))
        if self._spread is not None:
            lo, hi = self.hand.ranges[self._spread]
            q[:, self._spread] = np.where(np.isnan(spread), q[:, self._spread], np.clip(spread, lo, hi))
        return q

    def joint_record(self, poses: np.ndarray) -> dict[str, np.ndarray]:
        """The file's per-grasp hand data of assigned poses (docs/file-format.md, "Hands"):
        ``synergy`` (N,), ``pregrasp_qpos``, ``grasp_qpos`` (NaN rows where no nominal trial of the
        pose was simulated) and ``squeeze_qpos`` (N, n_joints; rad, :attr:`HandSpec.joints` order)."""
        poses = check_poses(poses)
        syn, sp = self.configuration(poses)
        nj = len(self.hand.joints)
        keys = pose_keys(poses).tolist()
        rest = np.array([self._rest.get(k, np.full(nj, np.nan)) for k in keys]).reshape(-1, nj)
        rest_T = np.array([self._rest_T.get(k, np.full((4, 4), np.nan)) for k in keys]).reshape(-1, 4, 4)
        return {"synergy": syn, "pregrasp_qpos": self.pregrasp(sp), "grasp_qpos": rest,
                "squeeze_qpos": self._targets(syn, sp), "rest_transforms": rest_T}

    def _rest_transforms(self, states: np.ndarray) -> np.ndarray:
        """(n,4,4) ``T_object_G`` of each state: the grasp frame in the object's frame once the
        fingers have closed (the object moves while they close: no gravity, nothing holds it)."""
        m, d = self.model, self._pose_data
        out = np.empty((len(states), 4, 4))
        for i, st in enumerate(states):
            d.qpos[:] = st[1:1 + m.nq]
            mujoco.mj_kinematics(m, d)
            T_w_palm, T_w_obj = np.eye(4), np.eye(4)
            T_w_palm[:3, :3], T_w_palm[:3, 3] = d.xmat[self._palm_body].reshape(3, 3), d.xpos[self._palm_body]
            T_w_obj[:3, :3], T_w_obj[:3, 3] = d.xmat[self.object_body].reshape(3, 3), d.xpos[self.object_body]
            out[i] = np.linalg.inv(self.hand.T_G_palm @ np.linalg.inv(T_w_palm) @ T_w_obj)
        return out

    # ------------------------------------------------------------------ states and controls
    def _states(self, qpos_obj: np.ndarray, q_open: np.ndarray) -> np.ndarray:
        """Initial states: the object at ``qpos_obj`` (n,7), the hand's joints at ``q_open`` (n, n_joints)."""
        m, d = self.model, self._datas[0]
        mujoco.mj_resetData(m, d)
        st = np.empty(self._nstate)
        out = np.empty((len(qpos_obj), self._nstate))
        uniq, inv = np.unique(q_open, axis=0, return_inverse=True)
        for u, q in enumerate(uniq):
            d.qpos[:] = self._scene_qpos(q)
            mujoco.mj_getState(m, d, st, _STATE)
            out[inv.reshape(-1) == u] = st
        sl = self._obj_qpos
        out[:, 1 + sl.start: 1 + sl.stop] = qpos_obj
        return out

    def _scene_qpos(self, q_open: np.ndarray) -> np.ndarray:
        q = self.model.qpos0.copy()
        q[self._hand_qadr] = self.hand.qpos(q_open)
        return q

    def _targets(self, synergy: np.ndarray, spread: np.ndarray | None = None) -> np.ndarray:
        """(n, n_joints) commanded closed targets per grasp (the spread joint held at its open value)."""
        table = np.stack([self.hand.targets(k) for k in range(len(self.hand.synergies))])
        out = table[synergy]
        if self._spread is not None and spread is not None:
            out[:, self._spread] = self.pregrasp(spread)[:, self._spread]
        return out

    def _controls(self, targets: np.ndarray, nstep: int, stage: str | None = None) -> np.ndarray:
        """(n, nstep, nu): the hand's joint targets held; the root servo's shake when ``stage``."""
        p = self.protocol
        c = np.zeros((len(targets), nstep, self.model.nu))
        c[:, :, self._act] = targets[:, None, :]
        if stage is not None:
            prof, dprof = _shake_profile(p)
            act, ff, amp = ((self._act_z, self._act_z_ff, p.shake_distance) if stage == "shake_z"
                            else (self._act_rx, self._act_rx_ff, p.shake_angle))
            c[:, :, act] = amp * prof[:nstep]
            c[:, :, ff] = amp * dprof[:nstep]
        return c

    def _rollout(self, states: np.ndarray, control: np.ndarray, models=None, force: np.ndarray | None = None) -> np.ndarray:
        """Final state after ``control`` (n, nstep, nu) from each state; ``force`` (n,3) N on the object."""
        return final_states(self.model, self._datas, self._runner, states, control, chunk=self.chunk,
                            body=self.object_body, force=force, models=models)

    # ------------------------------------------------------------------ queries
    def penetrates(self, qpos_obj: np.ndarray, q_open: np.ndarray | None = None) -> np.ndarray:
        """True where the hand open at ``q_open`` (n, n_joints; default its pre-shape) cuts into
        the object at ``qpos_obj`` (n,7) deeper than ``penetration_tol``."""
        m, d = self._pen_model, self._pen_data
        tol = -self.protocol.penetration_tol
        out = np.zeros(len(qpos_obj), bool)
        if q_open is None:
            q_open = np.tile(self.hand.preshape, (len(qpos_obj), 1))
        uniq, inv = np.unique(q_open, axis=0, return_inverse=True)
        bases = [self._scene_qpos(u) for u in uniq]
        inv = inv.reshape(-1)
        for i, q in enumerate(qpos_obj):
            d.qpos[:] = bases[inv[i]]
            d.qpos[self._obj_qpos] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            k = d.ncon
            if k:
                g = d.contact.geom[:k]
                pair = (self._finger[g[:, 0]] >= -1) ^ (self._finger[g[:, 1]] >= -1)
                out[i] = bool(np.any(pair & (d.contact.dist[:k] < tol)))
        return out

    def grip(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per state: touched (any hand geom within ``contact_dist`` of the object), fingers in
        contact (n, n_fingers) and opposed (an opposing pair touching from opposite sides)."""
        m, d = self.check_model, self._check_data
        nf = len(self.hand.fingers)
        touched = np.zeros(len(states), bool)
        fingers = np.zeros((len(states), nf), bool)
        opposed = np.zeros(len(states), bool)
        dmax = self.protocol.contact_dist
        for i, st in enumerate(states):
            mujoco.mj_setState(m, d, st, _STATE)
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            k = d.ncon
            if not k:
                continue
            g = d.contact.geom[:k]
            f1, f2 = self._finger[g[:, 0]], self._finger[g[:, 1]]
            o1, o2 = self._obj_geom[g[:, 0]], self._obj_geom[g[:, 1]]
            near = d.contact.dist[:k] <= dmax
            hand_first = near & (f1 >= -1) & o2
            hand_second = near & (f2 >= -1) & o1
            if not (hand_first.any() or hand_second.any()):
                continue
            touched[i] = True
            normal = d.contact.frame[:k, :3].copy()  # from geom1 to geom2
            normal[hand_second] *= -1.0  # now from the hand into the object
            fid = np.where(hand_first, f1, f2)
            use = (hand_first | hand_second) & (fid >= 0)
            sums = np.zeros((nf, 3))
            np.add.at(sums, fid[use], normal[use])
            # Opposition across the grasp: normals in the hand's x-y plane (the approach axis, the hand's
            # z at the trial's start, left out: fingers pressing an object onto the palm still oppose).
            Rh = d.xmat[self._palm_body].reshape(3, 3) @ self.hand.T_palm_G[:3, :3]
            sums -= np.outer(sums @ Rh[:, 2], Rh[:, 2])
            fingers[i] = np.bincount(fid[use], minlength=nf)[:nf] > 0
            n = sums / np.maximum(np.linalg.norm(sums, axis=1, keepdims=True), 1e-12)
            a, b = self._pairs[:, 0], self._pairs[:, 1]
            ok = fingers[i, a] & fingers[i, b] & (np.einsum("ij,ij->i", n[a], n[b]) < 0.0)
            opposed[i] = bool(ok.any())
        return touched, fingers, opposed

    # ------------------------------------------------------------------ stages
    def _close(self, states: np.ndarray, targets: np.ndarray, models, steps: np.ndarray, stable: np.ndarray) -> np.ndarray:
        """Close until every hand joint rests (checked every ``close_check``), then settle."""
        p = self.protocol
        st = states.copy()
        chunk, nmax = p.steps(p.close_check), p.steps(p.close_time)
        nq = self.model.nq
        vel = 1 + nq + self._hand_dof
        alive = np.arange(len(st))
        done = 0
        while len(alive) and done < nmax:
            k = min(chunk, nmax - done)
            sub = None if models is None else [models[i] for i in alive]
            before = st[alive]
            st[alive] = self._rollout(before, self._controls(targets[alive], k), sub)
            stable[alive] &= _stable(before, st[alive], k, p.timestep)
            steps[alive] += k
            done += k
            alive = alive[np.abs(st[alive][:, vel]).max(axis=1) >= p.rest_speed]
        k = p.steps(p.settle_time)
        before = st
        st = self._rollout(before, self._controls(targets, k), models)
        stable &= _stable(before, st, k, p.timestep)
        steps += k
        return st

    def _run(self, states: np.ndarray, targets: np.ndarray, models=None, weights: np.ndarray | None = None):
        """Close, then the two shakes with early exits. Returns touched, success, fitness, steps, grasp states."""
        p = self.protocol
        n = len(states)
        steps = np.zeros(n, np.int64)
        stable = np.ones(n, bool)
        fitness = np.zeros(n, np.int64)
        if n == 0:
            return np.zeros(0, bool), np.zeros(0, bool), fitness, steps, states
        st = self._close(states, targets, models, steps, stable)
        grasp = st.copy()
        touched, _, success = self.grip(st)
        touched &= stable
        success &= stable
        alive = np.flatnonzero(success)
        bounds = np.linspace(0, p.shake_steps, max(1, p.shake_checks) + 1).round().astype(int)
        for stage in ("shake_z", "shake_rx"):
            full = self._controls(targets, p.shake_steps, stage)
            for a, b in zip(bounds[:-1], bounds[1:]):
                if not len(alive) or b <= a:
                    continue
                sub = None if models is None else [models[i] for i in alive]
                nxt = self._rollout(st[alive], full[alive, a:b], sub, None if weights is None else weights[alive])
                ok = _stable(st[alive], nxt, b - a, p.timestep)
                stable[alive] &= ok
                steps[alive] += b - a
                st[alive] = nxt
                alive = alive[self.grip(nxt)[2] & ok]
            fitness[alive] += 1
        self.unstable_rollouts += int((~stable).sum())
        return touched, success, fitness, steps, grasp

    def _synergy_array(self, synergy, n: int) -> np.ndarray:
        s = np.broadcast_to(np.asarray(synergy, dtype=np.int64), (n,)).copy()
        if len(s) and (s.min() < 0 or s.max() >= len(self.hand.synergies)):
            raise ConfigError(f"synergy indices must lie in 0..{len(self.hand.synergies) - 1} "
                              f"({', '.join(x.name for x in self.hand.synergies)})")
        return s

    # ------------------------------------------------------------------ public (the engine contract)
    def evaluate(self, poses: np.ndarray, synergy: np.ndarray | int | None = None, *, seed: int = 0,
                 dr_trials: int | None = None, spread: np.ndarray | float | None = None) -> HandResults:
        """Every label of each ``T_object_handframe`` (N,4,4): collision query, nominal trial,
        ``dr_trials`` re-trials per success, labelled by the protocol's robust rule
        (:func:`~qdgset.sim.results.with_retrials`). ``synergy`` (N,) / ``spread`` (N,) rad: the
        hand configuration per pose; None: the one :meth:`assign` gave it."""
        poses = check_poses(poses)
        n = len(poses)
        ndr = self.protocol.dr_trials if dr_trials is None else int(dr_trials)
        if ndr < 0:
            raise ConfigError(f"dr_trials must be ≥ 0, got {ndr}")
        syn, sp = self._resolve(poses, synergy, spread)
        t0 = time.perf_counter()
        q = object_qpos(poses)
        q_open = self.pregrasp(sp)
        valid = ~self.penetrates(q, q_open)
        targets = self._targets(syn, sp)
        touched, success, fitness, steps = blank_outcomes(n)
        q_grasp = q_open.copy()
        rest_T = np.full((n, 4, 4), np.nan)
        ok = np.flatnonzero(valid)
        t1 = time.perf_counter()
        if len(ok):
            tch, suc, fit, stp, grasp = self._run(self._states(q[ok], q_open[ok]), targets[ok], None, self.weights(poses[ok]))
            touched[ok], success[ok], fitness[ok], steps[ok] = tch, suc, fit, stp
            q_grasp[ok] = grasp[:, 1 + self._act_qadr]
            rest_T[ok] = self._rest_transforms(grasp)
        for key, row, T in zip(pose_keys(poses).tolist(), q_grasp, rest_T):
            self._rest[key] = row
            self._rest_T[key] = T
        timings = {"query": t1 - t0, "trial": time.perf_counter() - t1}
        res = with_retrials(lambda p, s, k: self._retrials(p, syn[success], sp[success], s, k), poses, valid, touched,
                            success, fitness, steps, seed=seed, ndr=ndr, rule=self.label_rule, timings=timings)
        return HandResults(**{f.name: getattr(res, f.name) for f in fields(TrialResults)}, synergy=syn,
                           q_pregrasp=q_open, q_grasp=q_grasp, q_squeeze=targets)

    def collides(self, poses: np.ndarray) -> np.ndarray:
        """(N,) bool: the open hand (each pose's assigned spread, else the pre-shape) penetrates the object."""
        poses = check_poses(poses)
        keys = pose_keys(poses).tolist()
        sp = np.array([self._book.get(k, (0, np.nan))[1] for k in keys], float).reshape(-1)
        return self.penetrates(object_qpos(poses), self.pregrasp(sp))

    def weights(self, poses: np.ndarray, mass_factor: np.ndarray | float = 1.0) -> np.ndarray | None:
        """The object's weight (N) in the trial's world frame per pose; None without gravity."""
        return object_weights(self.protocol, self.obj.mass, poses, mass_factor)

    def retrials(self, poses: np.ndarray, seed: int, ndr: int, first: int = 0, *,
                 synergy: np.ndarray | int | None = None, spread: np.ndarray | float | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Randomised re-trials ``first .. first+ndr-1`` of each pose: (N, ndr) held through both
        shakes, and the steps they took per pose. Noise per (seed, pose key, index) as
        :func:`qdgset.sim.randomise.dr_perturbations`; a perturbed pose that penetrates fails.
        ``synergy`` / ``spread``: as :meth:`evaluate`."""
        poses = check_poses(poses)
        syn, sp = self._resolve(poses, synergy, spread)
        return self._retrials(poses, syn, sp, seed, ndr, first)

    def _retrials(self, poses: np.ndarray, syn: np.ndarray, sp: np.ndarray, seed: int, ndr: int, first: int = 0
                  ) -> tuple[np.ndarray, np.ndarray]:
        n = len(poses)
        pert = dr_perturbations(pose_keys(poses), seed, ndr, self.protocol, first)
        base = object_qpos(poses)
        R = np.transpose(poses[:, :3, :3], (0, 2, 1))  # R_G_obj
        com_w = base[:, :3] + R @ self.obj.com
        R2 = np.einsum("nkij,njl->nkil", pert.rotations, R)
        pos2 = com_w[:, None, :] + pert.positions - R2 @ self.obj.com
        flat = np.concatenate([pos2.reshape(-1, 3), mat2quat(R2.reshape(-1, 3, 3))], axis=1)
        q_open = np.repeat(self.pregrasp(sp), ndr, axis=0)
        holds = np.zeros(n * ndr, bool)
        steps = np.zeros(n * ndr, np.int64)
        ok = np.flatnonzero(~self.penetrates(flat, q_open))
        if len(ok):
            fr = pert.friction.reshape(-1)[ok]
            ma = pert.mass.reshape(-1)[ok]
            models = [self._randomised_model(f, m) for f, m in zip(fr, ma)]
            w = self.weights(np.repeat(poses, ndr, axis=0)[ok], ma)
            targets = self._targets(np.repeat(syn, ndr)[ok], np.repeat(sp, ndr)[ok])
            _, _, fit, stp, _ = self._run(self._states(flat[ok], q_open[ok]), targets, models, w)
            holds[ok] = fit == 2
            steps[ok] = stp
        return holds.reshape(n, ndr), steps.reshape(n, ndr).sum(axis=1)

    def _randomised_model(self, friction_factor: float, mass_factor: float) -> mujoco.MjModel:
        """A copy of the model with the object's friction and mass (and inertia) scaled."""
        m = copy.copy(self.model)
        g = np.flatnonzero(self._obj_geom)
        m.geom_friction[g, 0] = self.obj.friction * friction_factor
        m.body_mass[self.object_body] = self.obj.mass * mass_factor
        m.body_inertia[self.object_body] = self.model.body_inertia[self.object_body] * mass_factor
        mujoco.mj_setConst(m, self._setconst_data)
        return m


__all__ = ["HandEvaluator", "final_states", "HandProtocol", "HandResults", "QDG_HAND_1", "HAND_PROTOCOLS", "get_hand_protocol",
           "build_hand_model", "full_qpos", "hand_protocol_for", "QDG_HAND_2", "DEFAULT_HAND_PROTOCOL"]
