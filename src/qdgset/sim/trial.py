"""Batched, deterministic grasp trials (the qdg-shake protocols, docs/protocols.md) on one prepared object.

Usage::

    ev = Evaluator(prepare_object("mug.obj", mass=0.12), protocol=DEFAULT_PROTOCOL, threads=1)
    res = ev.evaluate(poses, seed=0)          # poses: (N,4,4) T_object_gripper
    res.success, res.robust, res.quality      # (N,) arrays

How a batch runs (each stage only for the trials still alive, so hopeless poses cost little):

1. collision query of the open hand at every pose (no stepping): penetration → ``valid = 0``;
2. close the fingers (``mujoco.rollout``, all valid trials in one call); contacts → touched/success;
3. shake 1 (translation) for the successes; both fingers still in contact → fitness 1;
4. shake 2 (rotation) for the survivors → fitness 2;
5. domain-randomised re-trials of every success (object pose noise, friction and mass factors),
   all in one batched rollout of per-trial model copies, each run through the same stages.

Determinism: every trial starts from a state built only from its pose (and, for re-trials, from noise
drawn from ``(seed, pose bytes, re-trial index)``), with a zero warm-start, on a model compiled once;
so outcomes are bit-identical whatever the batch size, thread count or order.

Size: about 500 lines for one class, :class:`Evaluator`, whose stages (queries, approach, closing,
shakes, re-trials) share its compiled models, data buffers and index tables; pose arithmetic and the
result type live in :mod:`qdgset.sim.poses` and :mod:`qdgset.sim.results`.
"""

from __future__ import annotations

import copy
import time

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from qdgset.errors import ConfigError
from qdgset.grippers.load import load_gripper
from qdgset.grippers.spec import GripperSpec
from qdgset.objects.prepare import PreparedObject
from qdgset.sim.collision import PenetrationScreen
from qdgset.sim.engine import route_mujoco_warnings
from qdgset.sim.label import RobustRule
from qdgset.sim.protocol import DEFAULT_PROTOCOL, Protocol, get_protocol
from qdgset.sim.poses import check_poses, mat2quat, object_qpos, object_weights, pose_keys, prepare_batch, slip
from qdgset.sim.randomise import dr_perturbations
from qdgset.sim.results import TrialResults, blank_outcomes, combine_results, with_retrials
from qdgset.sim.scene import Scene, build_scene

__all__ = ["Evaluator", "TrialResults", "combine_results", "check_poses", "object_qpos", "pose_keys", "mat2quat", "slip"]

_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
_CONTROL_SPEC_FORCE = int(mujoco.mjtState.mjSTATE_CTRL) | int(mujoco.mjtState.mjSTATE_XFRC_APPLIED)


def _stable(before: np.ndarray, after: np.ndarray, nsteps: int, dt: float) -> np.ndarray:
    """False where a rollout of ``nsteps`` went unstable: MuJoCo then resets the data (time too),
    so the final state's time falls short of the start time plus ``nsteps · dt``. Such a trial
    counts as failed at that stage (a reset state would otherwise be judged as if it were real)."""
    return after[:, 0] >= before[:, 0] + (nsteps - 0.5) * dt


class Evaluator:
    """Judges grasp poses on one object under one protocol (compile once, evaluate many batches).

    ``threads``: rollout threads (1 = the calling thread only). ``chunk``: trials per rollout call
    (bounds memory; results do not depend on it). ``gripper``: a built-in name, a spec file or a
    :class:`~qdgset.grippers.spec.GripperSpec` (default the Panda, docs/grippers.md).
    """

    def __init__(
        self,
        obj: PreparedObject,
        protocol: str | Protocol = DEFAULT_PROTOCOL,
        *,
        threads: int = 1,
        chunk: int = 256,
        robust_k: int = 3,
        gripper: str | GripperSpec | None = None,
    ) -> None:
        if threads < 1:
            raise ConfigError(f"threads must be ≥ 1, got {threads}")
        self.obj = obj
        self.protocol = get_protocol(protocol).validate()
        self.gripper: GripperSpec = load_gripper(gripper)
        self.scene: Scene = build_scene(obj, self.protocol, self.gripper)
        self.threads = int(threads)
        self.chunk = int(chunk)
        self.robust_k = int(robust_k)
        m = self.scene.model
        self._query_data = mujoco.MjData(self.scene.query_model)
        self._check_data = mujoco.MjData(self.scene.check_model)
        self._setconst_data = mujoco.MjData(m)
        # Fingers: qpos/qvel addresses, and a model that sees finger–object distances up to the
        # full opening (for the approach of event-driven closing).
        jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in ("finger_left", "finger_right")]
        self._finger_qpos = tuple(int(m.jnt_qposadr[j]) for j in jids)
        self._finger_qvel = tuple(int(m.jnt_dofadr[j]) for j in jids)
        # A parallel linkage's pad hinges (tied to -finger_*); the crank length converts pad
        # travel (m) to crank angle (rad).
        dids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in ("distal_left", "distal_right")]
        self._distal_qpos = tuple(int(m.jnt_qposadr[j]) for j in dids if j >= 0)
        self._distal_qvel = tuple(int(m.jnt_dofadr[j]) for j in dids if j >= 0)
        self._crank = self.gripper.crank if self.gripper.linkage else 1.0
        # A linkage's knuckles turn with the cranks: their points move at most reach·dq.
        kb = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in ("knuckle_left", "knuckle_right")]
        self._knuckle_geom = np.isin(m.geom_bodyid, [b for b in kb if b >= 0])
        self._finger_geom = np.zeros(m.ngeom, dtype=bool)
        self._finger_geom[np.concatenate([self.scene.left_geoms, self.scene.right_geoms])] = True
        self._advance_model = copy.copy(self.scene.check_model)
        self._advance_model.geom_margin[:] = 0.0
        self._advance_model.geom_margin[self._finger_geom] = self.gripper.max_opening
        if self._knuckle_geom.any():
            self._advance_model.geom_margin[self._knuckle_geom] = self.gripper.knuckle_reach * self.gripper.max_finger
        self._advance_data = mujoco.MjData(self._advance_model)
        # The query model's sweep volumes alone (the hand's own geoms collide with nothing there):
        # the reach half of the collision query; the penetration half runs on the trial's model.
        self._reach_model = copy.copy(self.scene.query_model)
        q_hand = np.flatnonzero(np.isin(self.scene.query_model.geom_bodyid, [
            self.scene.hand_body, m.geom_bodyid[self.scene.left_geoms[0]], m.geom_bodyid[self.scene.right_geoms[0]]]))
        q_hand = q_hand[~np.isin(q_hand, self.scene.query_sweep_geoms)]
        self._reach_model.geom_contype[q_hand] = 0
        self._reach_model.geom_conaffinity[q_hand] = 0
        self._pen_data = mujoco.MjData(m)
        self._data = mujoco.MjData(m)
        self._datas = [mujoco.MjData(m) for _ in range(self.threads)]
        self._runner = mj_rollout.Rollout(nthread=self.threads) if self.threads > 1 else None
        self._nstate = mujoco.mj_stateSize(m, _STATE_SPEC)
        self._template = self._initial_template()
        self._controls = self._stage_controls()
        self._is_obj = np.zeros(m.ngeom, dtype=bool)
        self._is_obj[self.scene.object_geoms] = True
        self._side = np.zeros(m.ngeom, dtype=np.int8)  # 1 left finger, 2 right finger, 3 hand body
        self._side[self.scene.left_geoms] = 1
        self._side[self.scene.right_geoms] = 2
        self._side[self.scene.hand_geoms] = 3
        self.unstable_rollouts = 0  # the engine contract (qdgset.sim.engine)
        route_mujoco_warnings()
        self.screen = PenetrationScreen.build(
            obj.parts, probe_depth=max(0.001, 2 * self.protocol.penetration_tol), reach=self.protocol.contact_dist,
            gripper=self.gripper,
        )

    # ------------------------------------------------------------------ setup
    def _initial_template(self) -> np.ndarray:
        m, d = self.scene.model, self._data
        mujoco.mj_resetData(m, d)
        for name in ("finger_left", "finger_right"):
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            d.qpos[m.jnt_qposadr[j]] = self.gripper.max_finger
        for a in self._distal_qpos:
            d.qpos[a] = -self.gripper.max_finger
        state = np.empty(self._nstate)
        mujoco.mj_getState(m, d, state, _STATE_SPEC)
        # State layout of mjSTATE_FULLPHYSICS starts with time, then qpos.
        assert np.allclose(state[1 : 1 + m.nq], d.qpos)
        return state

    def _stage_controls(self) -> dict[str, np.ndarray]:
        """Open-loop controls of each stage, (nstep, nu): references and feed-forward velocities.

        ``shake_z`` starts with the protocol's static hold (the lift) when ``hold_time`` > 0.
        """
        p, s = self.protocol, self.scene
        nu = self.scene.model.nu
        close = np.zeros((p.close_steps, nu))
        force = self.gripper.force(p)
        close[:, s.act_width] = -force
        t = (np.arange(p.shake_steps) + 1) * p.timestep
        phase = np.clip(t / p.shake_time, 0.0, 1.0)
        # Out to +1 and back, then to -1 and back; zero velocity at both ends and in the middle.
        sign = np.where(phase <= 0.5, 1.0, -1.0)
        profile = 0.5 * (1.0 - np.cos(4.0 * np.pi * phase)) * sign
        dprofile = 0.5 * 4.0 * np.pi / p.shake_time * np.sin(4.0 * np.pi * phase) * sign
        stages = {"close": close}
        for name, act, ff, amp in (
            ("shake_z", s.act_z, s.act_z_ff, p.shake_distance),
            ("shake_rx", s.act_rx, s.act_rx_ff, p.shake_angle),
        ):
            c = np.zeros((p.shake_steps, nu))
            c[:, s.act_width] = -force
            c[:, act] = amp * profile
            c[:, ff] = amp * dprofile
            if name == "shake_z" and p.hold_steps:
                hold = np.zeros((p.hold_steps, nu))
                hold[:, s.act_width] = -force
                c = np.concatenate([hold, c])
            stages[name] = c
        return stages

    def _check_bounds(self, stage: str) -> np.ndarray:
        """Step indices that end each check of a shake stage (the first 0)."""
        p = self.protocol
        n = max(1, p.shake_checks)
        shake = np.linspace(0, p.shake_steps, n + 1).round().astype(int)
        if stage == "shake_z" and p.hold_steps:
            hold = np.linspace(0, p.hold_steps, max(1, p.hold_checks) + 1).round().astype(int)
            return np.concatenate([hold, p.hold_steps + shake[1:]])
        return shake

    # ------------------------------------------------------------------ queries
    def _states_for(self, qpos_obj: np.ndarray) -> np.ndarray:
        states = np.repeat(self._template[None], len(qpos_obj), axis=0)
        sl = self.scene.object_qpos
        states[:, 1 + sl.start : 1 + sl.stop] = qpos_obj
        return states

    def _query(self, qpos_obj: np.ndarray, poses: np.ndarray | None = None, *, reach: bool = True
               ) -> tuple[np.ndarray, np.ndarray]:
        """(penetrating, reachable) for each object configuration, with the hand open.

        penetrating: the open hand cuts into the object deeper than the protocol's tolerance.
        reachable: the object meets the volume a finger sweeps while closing; where it does not,
        closing cannot touch it (exact, no simulation needed). With ``poses`` (the same
        configurations as T_object_gripper), a vectorised conservative pre-screen
        (:mod:`qdgset.sim.collision`) settles the clear cases; MuJoCo answers the rest, first the
        penetration on the hand alone, then, for the poses that do not penetrate, the reach on the
        sweep volumes alone (two cheap queries instead of one over every pair). ``reach=False``
        skips the second (all False).
        """
        s = self.scene
        sl = s.object_qpos
        tol = -self.protocol.penetration_tol
        reach_dist = self.protocol.contact_dist
        n = len(qpos_obj)
        pen = np.zeros(n, dtype=bool)
        out_reach = np.zeros(n, dtype=bool)
        todo = np.arange(n)
        if poses is not None and n:
            free, certain = self.screen.screen(poses)
            pen[certain] = True
            todo = np.flatnonzero(~(free | certain))
        m, d = s.model, self._pen_data
        base = self._template[1 : 1 + m.nq]
        is_obj = self._is_obj
        side = self._side
        for i in todo:
            d.qpos[:] = base
            d.qpos[sl] = qpos_obj[i]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            k = d.ncon
            if k:
                g = d.contact.geom[:k]
                hand = (side[g[:, 0]] > 0) | (side[g[:, 1]] > 0)
                pair = hand & (is_obj[g[:, 0]] | is_obj[g[:, 1]])
                pen[i] = bool(np.any((d.contact.dist[:k] < tol) & pair))
        if not reach:
            return pen, out_reach
        m, d = self._reach_model, self._query_data
        for i in todo[~pen[todo]]:
            d.qpos[:] = base
            d.qpos[sl] = qpos_obj[i]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            k = d.ncon
            out_reach[i] = bool(k and np.any(d.contact.dist[:k] <= reach_dist))
        return pen, out_reach

    def _penetrates(self, qpos_obj: np.ndarray, poses: np.ndarray | None = None) -> np.ndarray:
        """True where the open hand penetrates the object deeper than the tolerance."""
        return self._query(qpos_obj, poses, reach=False)[0]

    def collides(self, poses: np.ndarray) -> np.ndarray:
        """Collision query only: True where the open hand at ``T_object_gripper`` penetrates the object."""
        poses = check_poses(poses)
        return self._penetrates(object_qpos(poses), poses)

    def finger_clearance(self, poses: np.ndarray, cap: float = 0.03) -> np.ndarray:
        """(n,2) distance (m) from the open left and right finger to the object at the start of a
        trial for each ``T_object_gripper``, capped at ``cap``; negative where a finger cuts in."""
        poses = check_poses(poses)
        m = copy.copy(self.scene.check_model)
        m.geom_margin[:] = 0.0
        m.geom_margin[self._finger_geom] = cap  # the palm's distances are not asked for
        d = mujoco.MjData(m)
        out = np.full((len(poses), 2), float(cap))
        for i, st in enumerate(self._states_for(object_qpos(poses))):
            mujoco.mj_setState(m, d, st, _STATE_SPEC)
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            for k in range(d.ncon):
                g1, g2 = d.contact.geom1[k], d.contact.geom2[k]
                if self._is_obj[g1] == self._is_obj[g2]:
                    continue
                side = self._side[g2 if self._is_obj[g1] else g1]
                if side in (1, 2):
                    out[i, side - 1] = min(out[i, side - 1], float(d.contact.dist[k]))
        return out

    def _contacts(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Touch of each finger and the object's pose in the hand frame, per state.

        Returns (n,2) bools (left, right finger within ``contact_dist`` of the object) and (n,3,4)
        poses ``[R | p]`` of the object body in the hand body frame (m). Distances come from the
        check model (the hand's margins at ``contact_dist``; geometry, not mass or friction, so one
        model serves every re-trial).
        """
        m, d = self.scene.check_model, self._check_data
        out = np.zeros((len(states), 2), dtype=bool)
        pose = np.zeros((len(states), 3, 4))
        dist_max = self.protocol.contact_dist
        hb, ob = self.scene.hand_body, self.scene.object_body
        for i, st in enumerate(states):
            mujoco.mj_setState(m, d, st, _STATE_SPEC)
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            Rh = d.xmat[hb].reshape(3, 3)
            pose[i, :, :3] = Rh.T @ d.xmat[ob].reshape(3, 3)
            pose[i, :, 3] = Rh.T @ (d.xpos[ob] - d.xpos[hb])
            n = d.ncon
            if not n:
                continue
            g = d.contact.geom[:n]
            close = d.contact.dist[:n] <= dist_max
            obj1 = self._is_obj[g[:, 0]]
            obj2 = self._is_obj[g[:, 1]]
            other = np.where(obj1, g[:, 1], g[:, 0])
            touching = close & (obj1 ^ obj2)
            side = self._side[other[touching]]
            out[i, 0] = bool(np.any(side == 1))
            out[i, 1] = bool(np.any(side == 2))
        return out, pose

    # ------------------------------------------------------------------ rollout
    def _rollout(self, states: np.ndarray, control: np.ndarray, models=None, force: np.ndarray | None = None) -> np.ndarray:
        """Final state of each trajectory after applying ``control`` (nstep, nu) from ``states``.

        ``force``: (n,3) a constant force (N, world frame) on the object's centre of mass for each
        trajectory (its weight), passed to the rollout as ``xfrc_applied``; None = no force.
        """
        n = len(states)
        final = np.empty((n, self._nstate))
        nv = self.scene.model.nv
        m0 = self.scene.model
        for a in range(0, n, self.chunk):
            b = min(n, a + self.chunk)
            model = m0 if models is None else list(models[a:b])
            warm = np.zeros((b - a, nv))
            kw = {}
            ctrl = control[None]
            if force is not None:
                nstep = len(control)
                xfrc = np.zeros((b - a, m0.nbody, 6))
                xfrc[:, self.scene.object_body, :3] = force[a:b]
                ctrl = np.concatenate([
                    np.broadcast_to(control[None], (b - a, nstep, m0.nu)),
                    np.broadcast_to(xfrc.reshape(b - a, 1, -1), (b - a, nstep, 6 * m0.nbody)),
                ], axis=2)
                kw["control_spec"] = _CONTROL_SPEC_FORCE
            if self._runner is not None:
                st, _ = self._runner.rollout(model, self._datas, states[a:b], ctrl, initial_warmstart=warm, **kw)
            else:
                st, _ = mj_rollout.rollout(model, self._datas[0], states[a:b], ctrl, initial_warmstart=warm, **kw)
            final[a:b] = st[:, -1]
        return final

    def _run_stages(self, states: np.ndarray, models=None, weights: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Close, shake 1, shake 2 with early exits. Returns touched, success, fitness, steps, timings.

        ``weights``: (n,3) the object's weight (N, world frame) during the shakes, None = no gravity.
        Held at a check = both fingers touch the object and, with ``hold_max_slip`` > 0, the object
        point that sat at the pad centre after closing is still that close to it (:func:`slip`).
        """
        p = self.protocol
        n = len(states)
        touched, success, fitness, steps = blank_outcomes(n)
        timings = {"close": 0.0, "shake_z": 0.0, "shake_rx": 0.0, "contacts": 0.0}
        if n == 0:
            return touched, success, fitness, steps, timings

        def sub(idx):
            return None if models is None else [models[i] for i in idx]

        t0 = time.perf_counter()
        stable = np.ones(n, bool)
        if p.close_check > 0:
            st = self._close_event_driven(states, models, steps, timings, stable)
        else:
            st = self._rollout(states, self._controls["close"], models)
            stable &= _stable(states, st, p.close_steps, p.timestep)
            steps += p.close_steps
        t1 = time.perf_counter()
        c, pose0 = self._contacts(st)
        timings["close"] += t1 - t0
        timings["contacts"] += time.perf_counter() - t1
        c &= stable[:, None]
        touched[:] = c.any(axis=1)
        success[:] = c.all(axis=1)
        alive = np.flatnonzero(success)
        for stage in ("shake_z", "shake_rx"):
            control = self._controls[stage]
            bounds = self._check_bounds(stage)
            for a, b in zip(bounds[:-1], bounds[1:]):
                if len(alive) == 0 or b <= a:
                    continue
                t0 = time.perf_counter()
                st_alive = self._rollout(st[alive], control[a:b], sub(alive), None if weights is None else weights[alive])
                steps[alive] += b - a
                t1 = time.perf_counter()
                c, pose = self._contacts(st_alive)
                ok = _stable(st[alive], st_alive, b - a, p.timestep)
                stable[alive] &= ok
                held = c.all(axis=1) & ok
                if p.hold_max_slip > 0:
                    held &= slip(pose0[alive], pose, self.gripper.tcp_z) <= p.hold_max_slip
                timings[stage] += t1 - t0
                timings["contacts"] += time.perf_counter() - t1
                st[alive] = st_alive
                alive = alive[held]
            fitness[alive] += 1
        timings["unstable"] = timings.get("unstable", 0.0) + float((~stable).sum())
        self.unstable_rollouts += int((~stable).sum())
        return touched, success, fitness, steps, timings

    def _approach(self, states: np.ndarray) -> np.ndarray:
        """The states with the open fingers advanced to ``approach_gap`` before their first contact.

        Conservative advancement (:meth:`GripperSpec.advance`) on the distances of the advance
        model, which sees the fingers' and knuckles' distances up to their full travel. The fingers
        then get their terminal closing speed (``close_speed / 2`` each).
        """
        p = self.protocol
        m, d = self._advance_model, self._advance_data
        out = states.copy()
        jl, jr = self._finger_qpos
        vl, vr = self._finger_qvel
        nq = m.nq
        gap = p.approach_gap
        for i, st in enumerate(out):
            mujoco.mj_setState(m, d, st, _STATE_SPEC)

            def nearest(q: float) -> tuple[float | None, float | None]:
                d.qpos[jl] = d.qpos[jr] = q
                for a in self._distal_qpos:
                    d.qpos[a] = -q
                mujoco.mj_kinematics(m, d)
                mujoco.mj_collision(m, d)
                k = d.ncon
                g = d.contact.geom[:k]
                dist = d.contact.dist[:k]
                fing = self._finger_geom[g[:, 0]] | self._finger_geom[g[:, 1]]
                knk = self._knuckle_geom[g[:, 0]] | self._knuckle_geom[g[:, 1]]
                return (float(dist[fing].min()) if fing.any() else None,
                        float(dist[knk].min()) if knk.any() else None)

            q = self.gripper.advance(nearest, gap)
            st[1 + jl] = st[1 + jr] = q
            st[1 + nq + vl] = st[1 + nq + vr] = -0.5 * self.gripper.speed(p) / self._crank
            for a, v in zip(self._distal_qpos, self._distal_qvel):
                st[1 + a] = -q
                st[1 + nq + v] = 0.5 * self.gripper.speed(p) / self._crank
        return out

    def _close_event_driven(self, states: np.ndarray, models, steps: np.ndarray, timings: dict,
                            stable: np.ndarray | None = None) -> np.ndarray:
        """Close until the fingers rest (on the object, or shut; checked every ``close_check``), then settle."""
        p = self.protocol
        t0 = time.perf_counter()
        st = self._approach(states)
        timings["approach"] = timings.get("approach", 0.0) + time.perf_counter() - t0
        chunk = p.steps(p.close_check)
        nmax = p.steps(p.close_time)
        control = self._controls["close"]
        nq = self.scene.model.nq
        vl, vr = self._finger_qvel
        alive = np.arange(len(st))
        done = 0
        while len(alive) and done < nmax:
            k = min(chunk, nmax - done)
            sub = None if models is None else [models[i] for i in alive]
            before = st[alive]
            st[alive] = self._rollout(before, control[:k], sub)
            if stable is not None:
                stable[alive] &= _stable(before, st[alive], k, p.timestep)
            steps[alive] += k
            done += k
            # The fingers at rest (on the object, or shut on nothing): nothing changes any more.
            speed = np.maximum(np.abs(st[alive, 1 + nq + vl]), np.abs(st[alive, 1 + nq + vr]))
            alive = alive[speed * self._crank >= 1e-3]
        settle = p.steps(p.settle_time)
        before = st
        st = self._rollout(before, control[:settle], models)
        if stable is not None:
            stable &= _stable(before, st, settle, p.timestep)
        steps += settle
        return st

    def weights(self, poses: np.ndarray, mass_factor: np.ndarray | float = 1.0) -> np.ndarray | None:
        """The object's weight (N) in the trial's world frame for each ``T_object_gripper``; None without gravity."""
        return object_weights(self.protocol, self.obj.mass, poses, mass_factor)

    # ------------------------------------------------------------------ public
    @property
    def label_rule(self) -> RobustRule:
        """The robust label's rule: the protocol's, with k = ``robust_k`` under k-of-k (docs/protocols.md)."""
        return self.protocol.label_rule(self.robust_k)

    def evaluate(self, poses: np.ndarray, *, seed: int = 0, dr_trials: int | None = None) -> TrialResults:
        """Run the full protocol on each ``T_object_gripper`` in ``poses`` (N,4,4).

        ``dr_trials``: randomised re-trials per success (None → the protocol's ``dr_trials``;
        0 → none, quality stays NaN). ``robust`` = survived both shakes and robust by
        :attr:`label_rule` on the re-trials (only the shakes when no re-trials are run).
        """
        poses, ndr = prepare_batch(poses, dr_trials, self.protocol)
        n = len(poses)
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        q = object_qpos(poses)
        invalid, reachable = self._query(q, poses)
        timings["collision"] = time.perf_counter() - t0
        valid = ~invalid
        touched, success, fitness, steps = blank_outcomes(n)
        vidx = np.flatnonzero(valid & reachable)  # valid but unreachable: closes on air, no simulation
        tch, suc, fit, stp, tim = self._run_stages(self._states_for(q[vidx]), weights=self.weights(poses[vidx]))
        touched[vidx], success[vidx], fitness[vidx], steps[vidx] = tch, suc, fit, stp
        for k, v in tim.items():
            timings[k] = timings.get(k, 0.0) + v
        return with_retrials(self.retrials, poses, valid, touched, success, fitness, steps,
                             seed=seed, ndr=ndr, rule=self.label_rule, timings=timings)

    def retrials(self, poses: np.ndarray, seed: int, ndr: int, first: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """The engine contract's re-trials (:class:`qdgset.sim.engine.TrialEngine`): (n, ndr) holds (both shakes survived) and (n,) steps spent, for perturbed copies of each
        pose: re-trials ``first .. first+ndr-1`` (each one's noise depends only on seed, pose and index).

        The object is moved about its centre of mass by each re-trial's rotation and translation
        (object frame unchanged, so the weight's direction stays that of the nominal pose: gravity
        is fixed in the world, the hand's orientation in it is the pose's); friction and mass are
        scaled in a model copy of each re-trial.
        """
        n = len(poses)
        per = max(1, self.chunk // max(1, ndr))
        if n > per:
            # one model copy per re-trial: a slice at a time bounds memory (outcomes do not depend on it)
            parts = [self.retrials(poses[a : a + per], seed, ndr, first) for a in range(0, n, per)]
            return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
        keys = pose_keys(poses)
        pert = dr_perturbations(keys, seed, ndr, self.protocol, first)
        base = object_qpos(poses)
        R = np.transpose(poses[:, :3, :3], (0, 2, 1))  # R_G_obj
        com_w = base[:, :3] + R @ self.obj.com
        R2 = np.einsum("nkij,njl->nkil", pert.rotations, R)
        pos2 = com_w[:, None, :] + pert.positions - R2 @ self.obj.com
        flat = np.concatenate([pos2.reshape(-1, 3), mat2quat(R2.reshape(-1, 3, 3))], axis=1)
        pen, reach = self._query(flat)
        holds = np.zeros(n * ndr, bool)
        steps = np.zeros(n * ndr, np.int64)
        ok = np.flatnonzero(~pen & reach)
        if len(ok):
            fr = pert.friction.reshape(-1)[ok]
            ma = pert.mass.reshape(-1)[ok]
            models = [self._randomised_model(f, m) for f, m in zip(fr, ma)]
            w = self.weights(np.repeat(poses, ndr, axis=0)[ok], ma)
            _, _, fit, stp, _ = self._run_stages(self._states_for(flat[ok]), models, w)
            holds[ok] = fit == 2
            steps[ok] = stp
        return holds.reshape(n, ndr), steps.reshape(n, ndr).sum(axis=1)

    def _randomised_model(self, friction_factor: float, mass_factor: float) -> mujoco.MjModel:
        """A copy of the compiled model with the object's friction and mass scaled (nothing leaks back).

        Mass and inertia scale together (same shape, same density factor), and ``mj_setConst``
        recomputes what the compiler derived from them (subtree masses, the inverse weights that
        scale constraint softness), so the copy is the model MuJoCo would compile for that mass.
        """
        s = self.scene
        m = copy.copy(s.model)
        m.geom_friction[s.object_geoms, 0] = s.object_friction * friction_factor
        m.body_mass[s.object_body] = s.object_mass * mass_factor
        m.body_inertia[s.object_body] = s.model.body_inertia[s.object_body] * mass_factor
        mujoco.mj_setConst(m, self._setconst_data)
        return m

