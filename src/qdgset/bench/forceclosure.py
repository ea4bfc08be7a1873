"""``qdgset bench forceclosure FILE|FOLDER ...``: an outside check of hand grasps, DexGraspBench's
force-closure test rebuilt on qdgset's own scene (docs/protocols.md, "Outside check: force closure").

DexGraspBench (JYChen18/DexGraspBench, its ``fc`` setting) judges a multi-finger grasp by pushing
the object, with gravity off, in six directions, each from a fresh start. Per direction: the
hand's root is held at the grasp pose; the joints start at ``pregrasp_qpos``; their position
targets ramp to ``grasp_qpos`` (10 targets, 10 steps each) and on to ``squeeze_qpos`` (the same),
then stay at ``squeeze_qpos`` while a constant force of 10 N/kg × the object's test mass (0.1 kg:
1 N) pushes the object's centre of mass along -x, +x, -y, +y, -z or +z of the object frame for
500 steps of 4 ms (2 s), checked every 50 steps. The grasp passes when, at every check of every
direction, the object's frame origin has moved less than 5 cm and its orientation turned less than
15° from where it was before the fingers closed; a hand that, open at ``pregrasp_qpos``, cuts more
than 1 cm into the object fails without simulation.

This module runs that test on qdgset's hand grasp files: the scene is
:func:`qdgset.sim.hand_trial.build_hand_model`'s (the hand YAML's model, the object's convex parts)
with DexGraspBench's contact, solver and drive settings put in (see :class:`ForceClosureTest`),
every grasp and direction batched through ``mujoco.rollout``. The closing, identical for the six
directions, is simulated once per grasp and its end state pushed six ways. Deterministic: rows
never share state, and the result of a row depends on nothing but its grasp.

Printed per file (object, hand, grasps tested, pass rate, failures by cause) and pooled per hand;
``--json`` writes the same with every grasp's per-direction figures. Heavy imports are made inside
the functions (``qdgset`` imports every bench module for its parser).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.errors import ConfigError

#: The six pushes, in DexGraspBench's order: unit vectors of the object's frame at the test's start.
DIRECTIONS = np.array([[-1.0, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1]])
DIRECTION_NAMES = ("-x", "+x", "-y", "+y", "-z", "+z")
#: Failure causes, in the order a grasp is given one.
CAUSES = ("penetrated", "unstable", "moved", "turned")


@dataclass(frozen=True)
class Drive:
    """The hand's joint drive in the test: one position servo per actuated joint (``kp`` N·m/rad,
    ``kv`` N·m·s/rad, no force limit), joint ``damping`` (N·m·s/rad) and ``frictionloss`` (N·m), no
    armature; ``solimp_tail``: the hand geoms' solimp midpoint and power (DexGraspBench overwrites
    only the first three solimp numbers, so these stay the hand model's)."""

    kp: float
    kv: float
    damping: float
    frictionloss: float
    solimp_tail: tuple[float, float]
    source: str


#: DexGraspBench's drives of the hands it ships that qdgset ships too (by a name in the hand's name or model folder).
DRIVES: dict[str, Drive] = {
    "allegro": Drive(5.0, 0.0, 0.1, 0.0, (0.5, 2.0),
                     "DexGraspBench assets/hand/allegro/right_hand.xml: Menagerie's Allegro with kp 5, joint damping 0.1"),
    "leap": Drive(3.0, 0.01, 0.03, 0.001, (0.0001, 1.0),
                  "Menagerie leap_hand/right_hand.xml (kp 3, kv 0.01, damping 0.03, frictionloss 0.001), which "
                  "DexGraspBench includes as it is"),
}
#: For a hand DexGraspBench does not ship: its Allegro's drive.
FALLBACK_DRIVE = replace(DRIVES["allegro"], source="not a hand DexGraspBench ships: its Allegro's drive (kp 5, damping 0.1)")


def dexgraspbench_drive(hand) -> Drive:
    """DexGraspBench's drive for ``hand`` (a :class:`~qdgset.grippers.hand.HandSpec`): matched by
    ``allegro`` / ``leap`` in the hand's name or its model's folder, else :data:`FALLBACK_DRIVE`."""
    names = f"{hand.name} {Path(hand.model_path).parent.name}".lower()
    for key, drive in DRIVES.items():
        if key in names:
            return drive
    return FALLBACK_DRIVE


@dataclass(frozen=True)
class ForceClosureTest:
    """DexGraspBench's force-closure test (``fc`` setting; the file paths are its repository's).

    - ``mass`` (kg): every object weighs this in the test, its inertia scaled with it (DexGraspBench
      ``config/task/eval.yaml`` ``obj_mass: 0.1``, set through the density); None: the file's mass;
    - ``accel`` (N/kg): the push is ``accel × mass`` (``fc_mocap.py``: ``10 * direction * obj_mass``),
      unless ``force`` (N) is given;
    - ``friction``, ``torsional``: every geom's sliding and torsional friction (``miu_coef: [0.6,
      0.02]``), condim 4, elliptic cone, impratio 10, 2 noslip iterations (``hand_util.py``
      ``_set_friction``); ``rolling`` is MuJoCo's default, which DexGraspBench keeps;
    - hand geoms solref (0.005, 1), solimp (0.5, 0.99, 0.0001, ...) (``_add_hand``); object geoms
      MuJoCo's defaults (0.02, 1) and (0.9, 0.95, 0.001, 0.5, 2); equal priority, so MuJoCo mixes
      them (the mean); no margin;
    - 4 ms steps, implicitfast, gravity off, single-point convex contacts, no islands, 50 CCD
      iterations (MuJoCo 3.3.2's defaults, the version DexGraspBench pins);
    - the closing: ``ramp_targets`` targets from pregrasp to grasp, the same from grasp to squeeze,
      each held ``ramp_hold`` steps (``control_hand_with_interp``, 10 × 10);
    - the push: ``checks`` checks every ``check_steps`` steps (10 × 50 = 2 s);
    - pass: translation < ``max_translation`` (m) and rotation < ``max_rotation_deg`` at every
      check (``simulation_metrics``: 0.05 m, 15°); fail unsimulated where the open hand cuts deeper
      than ``max_penetration`` (m, ``max_pene: 0.01``);
    - ``drive``: ``dexgraspbench`` (:func:`dexgraspbench_drive`, ``kp`` overriding its gain) or
      ``qdgset`` (qdg-hand@2's own force-limited servos, damping and armature);
    - ``reference``: the pose the object's motion is measured from: ``start`` (DexGraspBench's:
      before the fingers close) or ``closed`` (where the closing left it: the pushes alone).
    """

    mass: float | None = 0.1
    accel: float = 10.0
    force: float | None = None
    friction: float = 0.6
    torsional: float = 0.02
    rolling: float = 0.0001
    timestep: float = 0.004
    ramp_targets: int = 10
    ramp_hold: int = 10
    checks: int = 10
    check_steps: int = 50
    max_translation: float = 0.05
    max_rotation_deg: float = 15.0
    max_penetration: float = 0.01
    hand_solref: tuple[float, float] = (0.005, 1.0)
    hand_solimp: tuple[float, float, float] = (0.5, 0.99, 0.0001)
    object_solref: tuple[float, float] = (0.02, 1.0)
    object_solimp: tuple[float, float, float, float, float] = (0.9, 0.95, 0.001, 0.5, 2.0)
    noslip_iterations: int = 2
    impratio: float = 10.0
    ccd_iterations: int = 50
    drive: str = "dexgraspbench"
    kp: float | None = None
    reference: str = "start"

    def validate(self) -> "ForceClosureTest":
        if self.mass is not None and not (np.isfinite(self.mass) and self.mass > 0):
            raise ConfigError(f"--mass must be a positive number of kilograms (or 'file'), got {self.mass}")
        if self.force is not None and not (np.isfinite(self.force) and self.force >= 0):
            raise ConfigError(f"--force must be a non-negative number of newtons, got {self.force}")
        if not (np.isfinite(self.accel) and self.accel >= 0):
            raise ConfigError(f"the push per kilogram must be non-negative, got {self.accel}")
        if self.friction < 0 or self.torsional < 0:
            raise ConfigError(f"--friction must be non-negative, got {self.friction}")
        if self.drive not in ("dexgraspbench", "qdgset"):
            raise ConfigError(f"--drive must be dexgraspbench or qdgset, got {self.drive!r}")
        if self.reference not in ("start", "closed"):
            raise ConfigError(f"--reference must be start or closed, got {self.reference!r}")
        if self.kp is not None and not (np.isfinite(self.kp) and self.kp > 0):
            raise ConfigError(f"--kp must be positive, got {self.kp}")
        if min(self.ramp_targets, self.ramp_hold, self.checks, self.check_steps) < 1:
            raise ConfigError("the test's ramps and checks need at least one step each")
        return self

    def push(self, object_mass: float) -> float:
        """The push (N) on an object whose test mass is ``object_mass`` (kg)."""
        return float(self.force) if self.force is not None else float(self.accel * object_mass)


@dataclass
class ForceClosureResults:
    """Per grasp (N rows) and per direction (N, 6; :data:`DIRECTIONS` order).

    ``translation`` (m) and ``rotation`` (deg) are the object's at the last check run in that
    direction (the failing check where it failed; NaN where not simulated); ``penetration`` (m) the
    deepest hand-object penetration seen at those checks. ``penetration_open`` is the gate's
    depth (the hand at ``q_pregrasp``), ``penetration_grasp`` the depth with the joints at
    ``q_grasp`` (DexGraspBench's ``ho_pene``, reported only). ``cause``: "" for a pass, else one of
    :data:`CAUSES` (``moved`` where a direction failed by translation, else ``turned``).
    ``closing_translation`` / ``closing_rotation``: the object's at the end of the closing, before
    any push (the same start for the six directions; NaN where not simulated)."""

    passed: np.ndarray
    direction_passed: np.ndarray
    translation: np.ndarray
    rotation: np.ndarray
    penetration: np.ndarray
    penetration_open: np.ndarray
    penetration_grasp: np.ndarray
    cause: np.ndarray
    closing_translation: np.ndarray
    closing_rotation: np.ndarray
    push: float
    mass: float
    drive: dict
    test: ForceClosureTest
    steps: int = 0
    seconds: float = 0.0


class ForceClosureScene:
    """The test's MuJoCo scene for one object and hand: :func:`~qdgset.sim.hand_trial.build_hand_model`
    with the test's settings put in (the world is the grasp frame ``G`` at the test's start)."""

    def __init__(self, obj, hand, test: ForceClosureTest | None = None, *, threads: int = 1, chunk: int = 64) -> None:
        import mujoco
        from mujoco import rollout as mj_rollout

        from qdgset.sim.hand_trial import PREFIX, QDG_HAND_2, build_hand_model  # lazy: see the module docstring

        self.test = test = (test or ForceClosureTest()).validate()
        if threads < 1 or chunk < 1:
            raise ConfigError(f"threads and chunk must be ≥ 1, got {threads}, {chunk}")
        self.obj, self.hand, self.threads, self.chunk = obj, hand, int(threads), int(chunk)
        proto = QDG_HAND_2.with_(timestep=test.timestep, noslip_iterations=test.noslip_iterations, impratio=test.impratio,
                                 solver_margin=0.0, torsional_friction=test.torsional, rolling_friction=test.rolling,
                                 solver_iterations=100, solver_tolerance=1e-8, ccd_iterations=test.ccd_iterations,
                                 cone="elliptic", multiccd=False, gravity=0.0)
        self.model = m = build_hand_model(obj, hand, proto)
        o = m.opt
        o.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        o.gravity[:] = 0.0
        for flag in ("mjDSBL_MULTICCD", "mjDSBL_ISLAND"):  # MuJoCo 3.3's defaults: single-point convex contacts, no islands
            if hasattr(mujoco.mjtDisableBit, flag):
                o.disableflags |= int(getattr(mujoco.mjtDisableBit, flag))
        B, J, A = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_ACTUATOR
        self.object_body = mujoco.mj_name2id(m, B, "object")
        adr = int(m.jnt_qposadr[mujoco.mj_name2id(m, J, "object")])
        self.obj_qpos = slice(adr, adr + 7)
        hand_body = np.array([(mujoco.mj_id2name(m, B, b) or "").startswith(PREFIX) for b in range(m.nbody)])
        self.hand_geom = hand_body[m.geom_bodyid]
        self.obj_geom = m.geom_bodyid == self.object_body
        self.drive = dexgraspbench_drive(hand) if test.drive == "dexgraspbench" else None
        tail = self.drive.solimp_tail if self.drive else (0.5, 2.0)
        for mask, solref, solimp in ((self.hand_geom, test.hand_solref, tuple(test.hand_solimp) + tuple(tail)),
                                     (self.obj_geom, test.object_solref, test.object_solimp)):
            m.geom_friction[mask] = [test.friction, test.torsional, test.rolling]
            m.geom_solref[mask] = solref
            m.geom_solimp[mask] = solimp
            m.geom_priority[mask] = 0
            m.geom_solmix[mask] = 1.0
            m.geom_condim[mask] = 4
            m.geom_margin[mask] = 0.0
            m.geom_gap[mask] = 0.0
        hm = hand.model
        self.hand_qadr = np.array([m.jnt_qposadr[mujoco.mj_name2id(m, J, PREFIX + mujoco.mj_id2name(hm, J, j))]
                                   for j in range(hm.njnt)], np.int64)
        self.hand_src = np.array([hm.jnt_qposadr[j] for j in range(hm.njnt)], np.int64)
        self.act = np.array([mujoco.mj_name2id(m, A, PREFIX + j) for j in hand.joints], np.int64)
        if self.drive is not None:
            kp = float(test.kp if test.kp is not None else self.drive.kp)
            for a in self.act:
                m.actuator_gainprm[a, :] = 0.0
                m.actuator_gainprm[a, 0] = kp
                m.actuator_biasprm[a, :] = 0.0
                m.actuator_biasprm[a, 1:3] = [-kp, -self.drive.kv]
                m.actuator_forcelimited[a] = 0
            dofs = np.array([m.jnt_dofadr[mujoco.mj_name2id(m, J, PREFIX + mujoco.mj_id2name(hm, J, j))]
                             for j in range(hm.njnt)], np.int64)
            m.dof_damping[dofs] = self.drive.damping
            m.dof_frictionloss[dofs] = self.drive.frictionloss
            m.dof_armature[dofs] = 0.0
        self.mass = float(m.body_mass[self.object_body])
        if test.mass is not None:
            f = float(test.mass) / self.mass
            m.body_mass[self.object_body] *= f
            m.body_inertia[self.object_body] *= f
            self.mass = float(test.mass)
        self._data = mujoco.MjData(m)
        mujoco.mj_setConst(m, self._data)
        self._state_spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = mujoco.mj_stateSize(m, self._state_spec)
        self._datas = [mujoco.MjData(m) for _ in range(self.threads)]
        self._runner = mj_rollout.Rollout(nthread=self.threads) if self.threads > 1 else None

    def drive_record(self) -> dict:
        if self.drive is None:
            return {"drive": "qdgset", "source": "qdg-hand@2's force-limited servos (docs/protocols.md, Hands)"}
        d = asdict(self.drive)
        if self.test.kp is not None:
            d["kp"], d["source"] = float(self.test.kp), f"kp {self.test.kp} given; otherwise {self.drive.source}"
        return {"drive": "dexgraspbench", **d}

    # ------------------------------------------------------------------ states and queries
    def states(self, qpos_obj: np.ndarray, q: np.ndarray) -> np.ndarray:
        """(n, nstate) states at rest: the object at ``qpos_obj`` (n,7), the hand's joints at ``q`` (n, J)."""
        import mujoco

        m, d = self.model, self._data
        out = np.empty((len(qpos_obj), self.nstate))
        for i in range(len(qpos_obj)):
            mujoco.mj_resetData(m, d)
            d.qpos[self.hand_qadr] = self.hand.qpos(q[i])[self.hand_src]
            d.qpos[self.obj_qpos] = qpos_obj[i]
            mujoco.mj_getState(m, d, out[i], self._state_spec)
        return out

    def penetration(self, states: np.ndarray) -> np.ndarray:
        """(n,) the deepest hand-object penetration (m, ≥ 0) in each state (a collision query)."""
        import mujoco

        m, d = self.model, self._data
        out = np.zeros(len(states))
        for i, st in enumerate(states):
            mujoco.mj_setState(m, d, st, self._state_spec)
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            k = d.ncon
            if not k:
                continue
            g = d.contact.geom[:k]
            pair = (self.hand_geom[g[:, 0]] & self.obj_geom[g[:, 1]]) | (self.hand_geom[g[:, 1]] & self.obj_geom[g[:, 0]])
            if pair.any():
                out[i] = max(0.0, -float(d.contact.dist[:k][pair].min()))
        return out

    def rollout(self, states: np.ndarray, control: np.ndarray, force: np.ndarray | None = None) -> np.ndarray:
        """Final states after ``control`` (n, nstep, nu) from ``states``; ``force`` (n,3) N on the
        object's centre of mass (world frame) throughout."""
        from qdgset.sim.hand_trial import final_states  # lazy: see the module docstring

        return final_states(self.model, self._datas, self._runner, states, control, chunk=self.chunk,
                            body=self.object_body, force=force)

    def _ramp(self, q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray:
        """(n, ramp_targets × ramp_hold, nu): targets stepping linearly from ``q_from`` (excluded) to ``q_to``."""
        t = self.test
        frac = np.arange(1, t.ramp_targets + 1) / t.ramp_targets
        tg = q_from[:, None, :] + frac[None, :, None] * (q_to - q_from)[:, None, :]
        c = np.zeros((len(q_from), t.ramp_targets * t.ramp_hold, self.model.nu))
        c[:, :, self.act] = np.repeat(tg, t.ramp_hold, axis=1)
        return c

    def _pose_error(self, states: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Translation (m) of the object's frame origin and its rotation (deg) from ``q0`` (n,7)."""
        q = states[:, 1 + self.obj_qpos.start: 1 + self.obj_qpos.stop]
        trans = np.linalg.norm(q[:, :3] - q0[:, :3], axis=1)
        quat = q[:, 3:] / np.linalg.norm(q[:, 3:], axis=1, keepdims=True)
        w = np.clip(np.einsum("ij,ij->i", quat, q0[:, 3:]), -1.0, 1.0)  # the scalar part of q · q0⁻¹
        return trans, np.degrees(2.0 * np.arccos(w))

    # ------------------------------------------------------------------ the test
    def run(self, poses: np.ndarray, q_pregrasp: np.ndarray, q_grasp: np.ndarray, q_squeeze: np.ndarray) -> ForceClosureResults:
        """The test of each grasp ``T_object_G`` (N,4,4) with its joint vectors (N, J; the hand's
        actuated joints, :attr:`HandSpec.joints` order)."""
        from qdgset.sim.poses import check_poses, object_qpos  # lazy: see the module docstring

        t0 = time.perf_counter()
        t = self.test
        poses = check_poses(poses)
        n, nj = len(poses), len(self.hand.joints)
        qs = [np.asarray(x, float).reshape(n, nj) for x in (q_pregrasp, q_grasp, q_squeeze)]
        if any(not np.all(np.isfinite(x)) for x in qs):
            raise ConfigError("joint vectors must be finite (a grasp never simulated has no grasp_qpos)")
        q_pre, q_gr, q_sq = qs
        q_obj = object_qpos(poses)
        st_open = self.states(q_obj, q_pre)
        pen_open = self.penetration(st_open)
        pen_grasp = self.penetration(self.states(q_obj, q_gr))
        penetrated = pen_open > t.max_penetration
        nd = len(DIRECTIONS)
        dir_ok = np.zeros((n, nd), bool)
        trans = np.full((n, nd), np.nan)
        rot = np.full((n, nd), np.nan)
        pen = np.full((n, nd), np.nan)
        unstable = np.zeros(n, bool)
        moved = np.zeros((n, nd), bool)
        closing_trans = np.full(n, np.nan)
        closing_rot = np.full(n, np.nan)
        steps = 0
        run = np.flatnonzero(~penetrated)
        if len(run):
            ctrl = np.concatenate([self._ramp(q_pre[run], q_gr[run]), self._ramp(q_gr[run], q_sq[run])], axis=1)
            dt = self.model.opt.timestep
            st = self.rollout(st_open[run], ctrl)
            steps += len(run) * ctrl.shape[1]
            ok = st[:, 0] >= (ctrl.shape[1] - 0.5) * dt  # MuJoCo resets a diverging rollout: its time falls short
            unstable[run[~ok]] = True
            closing_trans[run], closing_rot[run] = self._pose_error(st, q_obj[run])
            rows = np.repeat(run, nd)  # grasp of each (grasp, direction) row
            dirs = np.tile(np.arange(nd), len(run))
            S = np.repeat(st, nd, axis=0)
            R0 = _quat_mats(q_obj[rows, 3:])
            F = self.push(self.mass) * np.einsum("nij,nj->ni", R0, DIRECTIONS[dirs])
            q_ref = q_obj[rows] if t.reference == "start" else np.repeat(st[:, 1 + self.obj_qpos.start: 1 + self.obj_qpos.stop], nd, axis=0)
            hold = np.zeros((len(rows), t.check_steps, self.model.nu))
            hold[:, :, self.act] = q_sq[rows][:, None, :]
            alive = np.flatnonzero(np.repeat(ok, nd))
            pmax = np.zeros(len(rows))
            for _ in range(t.checks):
                if not len(alive):
                    break
                nxt = self.rollout(S[alive], hold[alive], F[alive])
                steps += len(alive) * t.check_steps
                good = nxt[:, 0] >= S[alive, 0] + (t.check_steps - 0.5) * dt
                tr, an = self._pose_error(nxt, q_ref[alive])
                pmax[alive] = np.maximum(pmax[alive], self.penetration(nxt))
                S[alive] = nxt
                r, d = rows[alive], dirs[alive]
                trans[r, d], rot[r, d], pen[r, d] = tr, an, pmax[alive]
                within = (tr < t.max_translation) & (an < t.max_rotation_deg)
                moved[r, d] = ~within & (tr >= t.max_translation)
                unstable[r[~good]] = True
                alive = alive[within & good]
            dir_ok[rows[alive], dirs[alive]] = True
        passed = dir_ok.all(axis=1) & ~penetrated & ~unstable
        cause = np.full(n, "", dtype=object)
        failed_dir = ~dir_ok
        cause[~passed & failed_dir.any(axis=1)] = "turned"
        cause[~passed & moved.any(axis=1)] = "moved"
        cause[unstable] = "unstable"
        cause[penetrated] = "penetrated"
        return ForceClosureResults(passed=passed, direction_passed=dir_ok, translation=trans, rotation=rot, penetration=pen,
                                   penetration_open=pen_open, penetration_grasp=pen_grasp, cause=cause.astype(str),
                                   closing_translation=closing_trans, closing_rotation=closing_rot,
                                   push=self.push(self.mass), mass=self.mass, drive=self.drive_record(), test=t, steps=int(steps),
                                   seconds=time.perf_counter() - t0)

    def push(self, mass: float) -> float:
        return self.test.push(mass)


def _quat_mats(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (n,3,3) of quaternions wxyz (n,4)."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                     np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                     np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], 1)


# ---------------------------------------------------------------------------- files
def targets(paths: list[str], objects: list[str] | None = None) -> list[dict[str, Any]]:
    """One entry per grasp file: each path a grasp file, a dataset folder (its done objects) or a
    plain folder of ``.h5`` files."""
    from qdgset.bench.retest import targets as dataset_targets  # lazy: see the module docstring
    from qdgset.dataset.catalog import catalog_path  # lazy: see the module docstring

    out: list[dict[str, Any]] = []
    for t in paths:
        p = Path(t)
        if p.is_dir() and not catalog_path(p).is_file():
            files = sorted(p.glob("*.h5"))
            if not files:
                raise ConfigError(f"{p}: neither a dataset nor a folder of grasp files (.h5)")
            out += [{"name": f.stem, "grasp_file": str(f), "task": None} for f in files]
        else:
            out += dataset_targets(p, objects if p.is_dir() else None)
    return out


def check_file(entry: dict[str, Any], test: ForceClosureTest, which: str = "robust", max_grasps: int | None = None,
               threads: int = 1, grasps: str = "settled") -> dict[str, Any]:
    """The test on one grasp file's grasps labelled ``which`` (robust, success or all simulated),
    ``grasps``: ``settled`` (the hand where its fingers came to rest on the object, pressing a little
    further: :func:`qdgset.dataset.dexgraspbench.settled_grasps`, what the DexGraspBench export writes) or
    ``recorded`` (the file's pose before closing, its open pre-shape and the synergy's full closing)."""
    from qdgset.dataset.dexgraspbench import hand_from_file  # lazy: see the module docstring
    from qdgset.dataset.graspfile import read_grasp_file  # lazy: see the module docstring
    from qdgset.objects.prepare import prepare_object  # lazy: see the module docstring

    g = read_grasp_file(entry["grasp_file"], genomes=False)
    if g.hand is None:
        raise ConfigError(f"{entry['grasp_file']}: a parallel-jaw grasp file: the force-closure test takes hand grasps "
                          "(qdgset search MESH --gripper HAND.yaml)")
    hand = hand_from_file(g)
    if tuple(g.hand["joint_names"]) != tuple(hand.joints):
        raise ConfigError(f"{entry['grasp_file']}: the file's joints differ from hand {hand.name}'s YAML (it changed since the search)")
    q_gr = np.asarray(g.hand["grasp_qpos"], float)
    simulated = np.all(np.isfinite(q_gr), axis=1)
    pick = {"robust": g.robust, "success": g.success, "all": np.ones(len(g), bool)}[which]
    rows = np.flatnonzero(np.asarray(pick, bool) & simulated)
    if max_grasps is not None:
        rows = rows[:max_grasps]
    if entry.get("task") is not None:
        from qdgset.pipeline.tasks import prepare_for_task  # lazy: see the module docstring

        obj = prepare_for_task(entry["task"])
    else:
        o = g.obj
        obj = prepare_object(g.mesh_path(), mass=o.mass if np.isfinite(o.mass) else None,
                             friction=o.friction if np.isfinite(o.friction) else 1.0, name=entry["name"])
    scene = ForceClosureScene(obj, hand, test, threads=threads)
    differ = 0
    if grasps == "settled":
        from qdgset.dataset.dexgraspbench import settle, settled_grasps  # lazy: see the module docstring

        block, differ = settle(g, hand, obj, rows)
        T, pre, gr, sq, _ = settled_grasps(g.transforms[rows], block, hand.ranges)
        res = scene.run(T, pre, gr, sq)
    else:
        res = scene.run(g.transforms[rows], np.asarray(g.hand["pregrasp_qpos"], float)[rows], q_gr[rows],
                        np.asarray(g.hand["squeeze_qpos"], float)[rows])
    return {"name": entry["name"], "grasp_file": entry["grasp_file"], "hand": hand.name, "which": which,
            "rows": rows, "file_mass": float(obj.mass), "result": res, "grasps": grasps, "resettled_differ": differ}


def figures(name: str, hand: str, results: list[ForceClosureResults]) -> dict[str, Any]:
    """Pass rate and failures by cause (and by direction) of one or more results."""
    passed = np.concatenate([r.passed for r in results]) if results else np.zeros(0, bool)
    cause = np.concatenate([r.cause for r in results]) if results else np.zeros(0, str)
    dirs = np.concatenate([r.direction_passed for r in results]) if results else np.zeros((0, 6), bool)
    pen_g = np.concatenate([r.penetration_grasp for r in results]) if results else np.zeros(0)
    ctr = np.concatenate([r.closing_translation for r in results]) if results else np.zeros(0)
    crot = np.concatenate([r.closing_rotation for r in results]) if results else np.zeros(0)
    test = results[0].test if results else ForceClosureTest()
    sim = cause != "penetrated"
    n = int(len(passed))
    with np.errstate(invalid="ignore"):
        before = (ctr >= test.max_translation) | (crot >= test.max_rotation_deg)
    return {"object": name, "hand": hand, "tested": n, "passed": int(passed.sum()),
            "pass_rate": float(passed.mean()) if n else float("nan"),
            **{c: int((cause == c).sum()) for c in CAUSES},
            "out_before_push": int(before.sum()),
            "closing_translation_mm_median": float(1000 * np.nanmedian(ctr)) if np.isfinite(ctr).any() else float("nan"),
            "closing_rotation_deg_median": float(np.nanmedian(crot)) if np.isfinite(crot).any() else float("nan"),
            "direction_failures": {d: int((~dirs[sim, k]).sum()) for k, d in enumerate(DIRECTION_NAMES)},
            "penetration_grasp_mm_mean": float(1000 * pen_g.mean()) if n else float("nan"),
            "penetration_grasp_mm_max": float(1000 * pen_g.max()) if n else float("nan")}


def summarise(parts: list[dict[str, Any]]) -> dict[str, Any]:
    files = [{**figures(p["name"], p["hand"], [p["result"]]), "which": p["which"], "grasp_file": p["grasp_file"],
              "seconds": p["result"].seconds, "steps": p["result"].steps} for p in parts]
    hands = [figures("pooled", h, [p["result"] for p in parts if p["hand"] == h])
             for h in sorted({p["hand"] for p in parts})]
    return {"files": files, "hands": hands}


def _grasp_rows(p: dict[str, Any]) -> list[dict[str, Any]]:
    r: ForceClosureResults = p["result"]

    def num(a):
        return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, float).ravel()]

    return [{"row": int(row), "passed": bool(r.passed[i]), "cause": str(r.cause[i]),
             "direction_passed": [bool(v) for v in r.direction_passed[i]],
             "translation_m": num(r.translation[i]), "rotation_deg": num(r.rotation[i]),
             "penetration_m": num(r.penetration[i]), "penetration_open_m": float(r.penetration_open[i]),
             "penetration_grasp_m": float(r.penetration_grasp[i]),
             "closing_translation_m": num(r.closing_translation[i:i + 1])[0], "closing_rotation_deg": num(r.closing_rotation[i:i + 1])[0]}
            for i, row in enumerate(p["rows"])]


# ---------------------------------------------------------------------------- command line
def register(sub) -> None:
    p = sub.add_parser("forceclosure", help="DexGraspBench's force-closure test on hand grasp files: six 1 N pushes, pass rates")
    p.add_argument("targets", nargs="+", help="hand grasp files (.h5), dataset folders or folders of grasp files")
    p.add_argument("--which", choices=("robust", "success", "all"), default="robust",
                   help="which grasps of each file (default robust; all = every simulated grasp)")
    p.add_argument("--mass", default="0.1", help="the object's mass in the test, kg, or 'file' (default 0.1, DexGraspBench's)")
    p.add_argument("--force", type=float, default=None, help="the push, N (default 10 N/kg × the test mass: 1 N)")
    p.add_argument("--friction", type=float, default=0.6, help="sliding friction of every geom (default 0.6, DexGraspBench's)")
    p.add_argument("--drive", choices=("dexgraspbench", "qdgset"), default="dexgraspbench",
                   help="the fingers' servos: DexGraspBench's (default: kp 5 Allegro, 3 LEAP, no force limit) or qdg-hand@2's")
    p.add_argument("--kp", type=float, default=None, help="the servos' gain, N·m/rad (default: DexGraspBench's for the hand)")
    p.add_argument("--reference", choices=("start", "closed"), default="start",
                   help="measure the object's motion from its pose before the fingers close (default, DexGraspBench's) "
                        "or from where the closing left it (the pushes alone)")
    p.add_argument("--grasps", choices=("settled", "recorded"), default="settled",
                   help="settled (default): the hand where its fingers came to rest on the object, pressing 0.05 rad "
                        "further, as the DexGraspBench export writes it; recorded: the file's pose before closing, "
                        "the open pre-shape and the synergy's full closing")
    p.add_argument("--max-grasps", type=int, default=None, help="test at most this many grasps per file (the first ones)")
    p.add_argument("--objects", default=None, help="comma-separated object names of a dataset (default: every done object)")
    p.add_argument("--threads", type=int, default=1, help="rollout threads (default 1; results do not depend on it)")
    p.add_argument("--json", default=None, metavar="FILE", help="also write the figures and every grasp's results as JSON")
    p.set_defaults(func=run)


def _test_from_args(args: argparse.Namespace) -> ForceClosureTest:
    if str(args.mass).lower() == "file":
        mass = None
    else:
        try:
            mass = float(args.mass)
        except ValueError:
            raise ConfigError(f"--mass must be a number of kilograms or 'file', got {args.mass!r}") from None
    if args.max_grasps is not None and args.max_grasps < 1:
        raise ConfigError(f"--max-grasps must be ≥ 1, got {args.max_grasps}")
    if args.threads < 1:
        raise ConfigError(f"--threads must be ≥ 1, got {args.threads}")
    return ForceClosureTest(mass=mass, force=args.force, friction=args.friction, drive=args.drive, kp=args.kp,
                            reference=args.reference).validate()


def run(args: argparse.Namespace) -> int:
    from qdgset.paths import check_output_file  # lazy: see the module docstring

    test = _test_from_args(args)
    if args.json:
        check_output_file(args.json, arg="--json")
    entries = targets(args.targets, args.objects.split(",") if args.objects else None)
    parts = [check_file(e, test, args.which, args.max_grasps, args.threads, args.grasps) for e in entries]
    out = summarise(parts)
    r0 = parts[0]["result"]
    mass = "the file's mass" if test.mass is None else f"{test.mass:g} kg"
    print(f"bench forceclosure: DexGraspBench's force-closure test on the {args.which} grasps; pushes ±x ±y ±z of "
          f"{'%.3g N' % test.force if test.force is not None else f'{test.accel:g} N/kg × the mass'} ({mass}), "
          f"2 s each, gravity off; pass: < {100 * test.max_translation:g} cm and < {test.max_rotation_deg:g}° at every check, "
          f"open hand ≤ {100 * test.max_penetration:g} cm into the object; friction {test.friction:g}; drive: {r0.drive['source']}")
    if args.grasps == "settled":
        differ = sum(p["resettled_differ"] for p in parts)
        print("grasps settled: the hand where its fingers came to rest on the object (the file's rest_transforms, or its "
              f"nominal closing run again: {differ} of {sum(len(p['rows']) for p in parts)} rows then rested elsewhere than "
              "the file says), pre-grasp / squeeze 0.05 rad open / closed from there")
    else:
        print("grasps as recorded: the hand's pose before closing, its open pre-shape, the synergy's full closing")
    head = (f"{'object':<24} {'hand':<16} {'tested':>6} {'passed':>6} {'pass rate':>9} {'penetr.':>7} {'moved':>6} {'turned':>6} "
            f"{'unstab.':>7} {'out@close':>9}  fails by push " + " ".join(f"{d:>3}" for d in DIRECTION_NAMES) + "  pen@grasp mm")
    print(head)

    def line(r: dict[str, Any]) -> str:
        rate = f"{r['pass_rate']:.1%}" if r["tested"] else "-"
        pen = f"{r['penetration_grasp_mm_mean']:.2f}/{r['penetration_grasp_mm_max']:.2f}" if r["tested"] else "-"
        return (f"{r['object'][:24]:<24} {r['hand'][:16]:<16} {r['tested']:>6,} {r['passed']:>6,} {rate:>9} {r['penetrated']:>7,} "
                f"{r['moved']:>6,} {r['turned']:>6,} {r['unstable']:>7,} {r['out_before_push']:>9,}               "
                + " ".join(f"{r['direction_failures'][d]:>3}" for d in DIRECTION_NAMES) + f"  {pen}")

    for r in out["files"]:
        print(line(r))
    print("pooled per hand:")
    for r in out["hands"]:
        print(line(r))
    secs = sum(p["result"].seconds for p in parts)
    steps = sum(p["result"].steps for p in parts)
    print(f"{steps:,} steps in {secs:.1f} s ({steps / max(secs, 1e-9):,.0f} steps/s, {args.threads} thread(s))")
    if args.json:
        doc = {"targets": list(args.targets), "which": args.which, "grasps_as": args.grasps,
               "test": {**asdict(test), "directions": list(DIRECTION_NAMES)}, "drive": r0.drive, **out,
               "grasps": {p["grasp_file"]: _grasp_rows(p) for p in parts}}
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(doc, fh, indent=2)
    return 0


__all__ = ["DIRECTIONS", "DIRECTION_NAMES", "DRIVES", "Drive", "ForceClosureResults", "ForceClosureScene", "ForceClosureTest",
           "check_file", "dexgraspbench_drive", "figures", "summarise", "targets"]
