"""The grasp trial of :mod:`qdgset.sim.trial` on PyBullet: an independent second opinion on labels.

Usage::

    ev = PyBulletEvaluator(prepare_object("mug.obj", mass=0.12), protocol=DEFAULT_PROTOCOL)
    res = ev.evaluate(poses, seed=0)           # poses: (N,4,4) T_object_gripper -> TrialResults
    agreement(mujoco_evaluator.evaluate(poses), res)

Same protocol, same labels, same public interface as :class:`qdgset.sim.trial.Evaluator` (docs/protocols.md):
collision query of the open hand, close under a constant 70 N per finger, shake along the approach
axis, shake about the hand's ``x`` axis, early exits after each stage, domain-randomised re-trials of
every success drawn from :func:`qdgset.sim.randomise.dr_perturbations` (the same noise as MuJoCo's).

How the scene maps onto PyBullet (one DIRECT physics client per evaluator, no gravity; world frame
= gripper frame ``G`` at the start of a trial):

- hand: one multibody with a fixed, shapeless base at the origin and four links, ``shake_z``
  (prismatic along ``z``), ``hand`` (revolute about ``x`` through ``(0, 0, rotation_pivot_z)``,
  the gripper's hand hull, :class:`qdgset.grippers.spec.GripperSpec`), ``finger_left`` / ``finger_right``
  (prismatic along ``±x`` at the spec's ``finger_joint_z``, limits 0 to ``max_finger``, the finger hulls). The two
  shake joints are position servos that reach the reference exactly each substep (``positionGain =
  velocityGain = 1``, target velocity 0, 10 kN: kinematic driving through the constraint solver, so
  contacts see the hand's velocity). Each finger is a velocity motor at half the gripper's closing
  speed with its force as the cap (free closing speed as MuJoCo's damping, full force when blocked) and a gear
  constraint (ratio -1) couples them like MuJoCo's equality constraint. Finger link mass =
  ``finger_mass + finger_armature`` (the drive's reflected inertia, which PyBullet has no armature for).
- object: one multibody whose base frame is the object's principal frame at its centre of mass
  (so PyBullet's inertial-frame conventions cannot shift it), mass and principal moments from the
  PreparedObject; convex part 0 on the base, each further part on its own link with a fixed joint
  and a negligible mass (PyBullet keeps at most 16 shapes per compound, and only from files, so no
  compounds are used: any number of parts works). Lateral friction ``obj.friction`` on the object
  and 1 on the hand (Bullet multiplies the two, MuJoCo takes the object's: equal), spinning friction
  ``torsional_friction`` and rolling friction ``rolling_friction`` on the object, 0 on the hand
  (Bullet combines these as ``a.spin · b.friction + b.spin · a.friction``: equal again). Linear and
  angular damping 0 (PyBullet's default is 0.04), set once per multibody on its base: PyBullet's
  ``changeDynamics`` silently applies a whole call to the base when it names a base-only property
  (damping, collision margin) for a link, so per-link calls carry only per-link properties and
  :meth:`PyBulletEvaluator.dynamics` reads everything back (tested).
- collision margin: Bullet pads every convex hull by its margin (1 mm by default, 2 mm per pair).
  Rather than shrinking the margin (EPA's penetration depths get unreliable near zero margin), every
  hull is eroded by the margin first (its face planes moved inwards, a halfspace intersection), so
  that hull + margin is the original solid with edges rounded by 1 mm: distances, contacts and the
  closed width match the true geometry. Hulls too thin to erode keep their padding (counted in
  ``info["unshrunk_parts"]``).
- stepping: ``substeps`` PyBullet steps per protocol timestep (default: as many as make Bullet's
  step at most 1 ms: 1 for ``qdg-shake``'s 1 ms, 2 for ``qdg-shake-fast``'s 2 ms). Bullet's velocity-level PGS solver (50 iterations) needs
  the finer step: at 2 ms a 70 N squeeze on a heavy object sinks millimetres into the pads, at 1 ms
  labels agree with 0.25 ms runs on 99.5 % of the box poses tried. Stage durations and the shake
  profiles are the protocol's, sampled at every substep. ``steps`` counts protocol timesteps, as
  MuJoCo's does. Friction anchors are on (``frictionAnchor``): without them Bullet's static
  friction creeps (a grasped box slid 0.8 mm per rotation shake at 1 ms, 3 mm at 4 ms).
- contacts: touch / success / held from ``getClosestPoints`` of each finger link with the object at
  the end of closing and at each of the protocol's ``shake_checks`` checks per shake (out at the
  first failed one, as MuJoCo's) with ``distance <= contact_dist`` (a fresh query, the equivalent of
  MuJoCo's ``mj_collision`` on the final state; ``getContactPoints`` would also return cached
  manifold points up to Bullet's contact-breaking threshold, 2 cm away).
- clean state: every trial (re-trials included) runs in a freshly reset world
  (``resetSimulation`` and a rebuild of both bodies, 2–10 ms): no cached manifold, warm-start impulse,
  broadphase ordering, friction or mass can carry over from an earlier trial, so results do not
  depend on batch order or on DR re-trials run before (tested).

Quaternions: PyBullet's are ``xyzw`` (scipy's order); MuJoCo's ``wxyz`` never appear here.

Size: over 600 lines because it is a whole second engine in one class (world building, queries,
stages, re-trials) plus the mapping notes above; the shared pieces (poses, results, noise, metrics)
are imported from the sim modules MuJoCo uses.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, HalfspaceIntersection
from scipy.spatial.transform import Rotation

from qdgset.errors import ConfigError
from qdgset.grippers.load import load_gripper
from qdgset.grippers.spec import GripperSpec
from qdgset.grippers.panda import box_inertia
from qdgset.objects.prepare import PreparedObject
from qdgset.sim.metrics import confusion
from qdgset.sim.protocol import DEFAULT_PROTOCOL, Protocol, get_protocol
from qdgset.sim.randomise import dr_perturbations
from qdgset.sim.poses import check_poses, object_weights, pose_keys, prepare_batch, slip
from qdgset.sim.label import RobustRule
from qdgset.sim.results import TrialResults, blank_outcomes, with_retrials

#: Bullet's default collision margin of convex hulls (m); every hull is eroded by it.
BULLET_MARGIN = 0.001

# Link indices of the hand multibody.
_Z, _HAND, _LEFT, _RIGHT = 0, 1, 2, 3
_SERVO_FORCE = 1.0e4


def erode_hull(vertices: np.ndarray, margin: float) -> np.ndarray | None:
    """Vertices of the convex hull of ``vertices`` with every face plane moved ``margin`` inwards.

    The Minkowski sum of the result with a ball of radius ``margin`` (what Bullet collides) is the
    original hull with rounded edges. None where the hull is too thin to erode.
    """
    v = np.asarray(vertices, dtype=float)
    if margin <= 0:
        return v
    try:
        hull = ConvexHull(v)
    except Exception:
        return None
    eq = hull.equations.copy()  # n·x + d <= 0 inside, |n| = 1
    eq[:, 3] += margin
    centre = v[hull.vertices].mean(axis=0)
    inside = eq[:, :3] @ centre + eq[:, 3]
    if inside.max() >= -1e-6:
        # The centroid is not safely inside: use the Chebyshev centre of the eroded polytope.
        from scipy.optimize import linprog

        A = np.hstack([eq[:, :3], np.ones((len(eq), 1))])
        res = linprog([0, 0, 0, -1], A_ub=A, b_ub=-eq[:, 3], bounds=[(None, None)] * 3 + [(0, None)])
        if not res.success or res.x[3] < 1e-6:
            return None
        centre = res.x[:3]
    try:
        hs = HalfspaceIntersection(eq, centre)
        pts = hs.intersections
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        out = pts[ConvexHull(pts).vertices]
    except Exception:
        return None
    return out


@dataclass
class _Built:
    hand: int
    obj: int
    n_obj_links: int


class PyBulletEvaluator:
    """Judges grasp poses on one object under one protocol, on PyBullet (same API as ``Evaluator``).

    ``substeps``: PyBullet steps per protocol timestep. ``solver_iterations``: PGS iterations.
    Every hull is eroded by :data:`BULLET_MARGIN`, the margin PyBullet gives convex meshes (checked on
    every build).
    """

    def __init__(
        self,
        obj: PreparedObject,
        protocol: str | Protocol = DEFAULT_PROTOCOL,
        *,
        robust_k: int = 3,
        substeps: int | None = None,
        solver_iterations: int = 50,
        friction_anchor: bool | None = None,
        gripper: str | GripperSpec | None = None,
    ) -> None:
        import pybullet
        from pybullet_utils import bullet_client

        self.obj = obj
        self.protocol = get_protocol(protocol).validate()
        self.gripper: GripperSpec = load_gripper(gripper)
        if substeps is None:
            substeps = max(1, int(np.ceil(self.protocol.timestep / 0.001 - 1e-9)))
        if substeps < 1:
            raise ConfigError(f"substeps must be ≥ 1, got {substeps}")
        self.robust_k = int(robust_k)
        self.substeps = int(substeps)
        self.solver_iterations = int(solver_iterations)
        # None: the protocol's choice (bullet_friction_anchor).
        self.friction_anchor = int(self.protocol.bullet_friction_anchor if friction_anchor is None else friction_anchor)
        self.margin = BULLET_MARGIN
        self._pb = pybullet
        self._c = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        self.info: dict = {"unshrunk_parts": 0, "unshrunk_hand": 0}
        self.unstable_rollouts = 0  # the engine contract (qdgset.sim.engine); PyBullet resets nothing
        self._prepare_geometry()
        self._prepare_references()
        self._query: _Built | None = None
        self._checked = False

    @property
    def settings(self) -> dict:
        """Engine settings that, with the protocol, determine the labels (store them with results)."""
        from importlib.metadata import version

        return {
            "engine": "pybullet",
            "pybullet": version("pybullet"),
            "protocol": self.protocol.id,
            "substeps": self.substeps,
            "solver_iterations": self.solver_iterations,
            "margin": self.margin,
            "friction_anchor": bool(self.friction_anchor),
            "gripper": self.gripper.name,
        }

    def __enter__(self) -> "PyBulletEvaluator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Disconnect the physics client (also done when the evaluator is garbage-collected)."""
        c = getattr(self, "_c", None)
        if c is not None:
            try:
                c.disconnect()
            except Exception:
                pass
            self._c = None

    def __del__(self) -> None:  # pragma: no cover - best effort
        self.close()

    # ------------------------------------------------------------------ setup
    def _erode(self, v: np.ndarray, kind: str) -> np.ndarray:
        out = erode_hull(v, self.margin)
        if out is None:
            self.info[kind] += 1
            return np.asarray(v, dtype=float)
        return out

    def _prepare_geometry(self) -> None:
        p, obj = self.protocol, self.obj
        gs = self.gripper
        g = gs.geometry
        piv = np.array([0.0, 0.0, p.rotation_pivot_z])
        self._hand_v = self._erode(g.hand, "unshrunk_hand") - piv  # in the hand link frame (at the pivot)
        self._left_v = self._erode(g.finger_left, "unshrunk_hand")
        self._right_v = self._erode(g.finger_right, "unshrunk_hand")
        self._hand_com = np.array([0.0, 0.0, 0.5 * (g.hand.max(0)[2] + g.hand.min(0)[2])]) - piv
        self._hand_I = box_inertia(gs.hand_mass, g.hand.max(0) - g.hand.min(0))
        self._left_com = 0.5 * (g.finger_left.max(0) + g.finger_left.min(0))
        self._right_com = 0.5 * (g.finger_right.max(0) + g.finger_right.min(0))
        self._finger_mass = gs.finger_mass + p.finger_armature
        self._finger_I = box_inertia(self._finger_mass, g.finger_left.max(0) - g.finger_left.min(0))
        self._finger_z = gs.finger_joint_z - p.rotation_pivot_z
        if gs.linkage:
            # Per side: the knuckle link at the pivot (hinge about ±y) and the finger link at the
            # crank's end (hinge tied to the knuckle's, counter-rotating): docs/grippers.md.
            sides = gs.linkage_sides()
            self._left_v, self._right_v = (self._erode(local, "unshrunk_hand") for _, _, local, _ in sides)
            self._left_com, self._right_com = (0.5 * (local.max(0) + local.min(0)) for _, _, local, _ in sides)
            self._pivots = [pivot - piv for pivot, _, _, _ in sides]
            self._c0 = [c0 for _, c0, _, _ in sides]
            self._knuckle_v = [None if k is None else self._erode(k, "unshrunk_hand") for _, _, _, k in sides]
            self._knuckle_mass = max(gs.knuckle_mass, 1e-3)
            self._knuckle_I = box_inertia(self._knuckle_mass, np.array([0.01, 0.01, gs.crank]))
            # Links in depth-first order (PyBullet reorders them so otherwise): knuckle, finger, knuckle, finger.
            self._left, self._right, self._drive, self._distal = 3, 5, (2, 4), (3, 5)
        else:
            self._left, self._right, self._drive, self._distal = _LEFT, _RIGHT, (_LEFT, _RIGHT), ()
        self._crank = gs.crank if gs.linkage else 1.0
        # Object: principal frame P at the centre of mass (right-handed).
        w, V = np.linalg.eigh(0.5 * (obj.inertia + obj.inertia.T))
        if np.linalg.det(V) < 0:
            V[:, 2] = -V[:, 2]
        self._obj_I = np.maximum(w, 1e-12)
        self._T_obj_P = np.eye(4)
        self._T_obj_P[:3, :3] = V
        self._T_obj_P[:3, 3] = obj.com
        self._parts_P = [self._erode((np.asarray(part) - obj.com) @ V, "unshrunk_parts") for part in obj.parts]
        if not self._parts_P:
            raise ConfigError("object has no convex parts")

    def _prepare_references(self) -> None:
        """Shake references at the end of every substep (cosine profile of trial.py's Evaluator)."""
        p = self.protocol
        n = p.shake_steps * self.substeps
        t = (np.arange(n) + 1) * (p.timestep / self.substeps)
        phase = np.clip(t / p.shake_time, 0.0, 1.0)
        sign = np.where(phase <= 0.5, 1.0, -1.0)
        self._profile = 0.5 * (1.0 - np.cos(4.0 * np.pi * phase)) * sign

    # ------------------------------------------------------------------ world
    def _setup_world(self) -> None:
        c, p = self._c, self.protocol
        c.resetSimulation()
        c.setGravity(0.0, 0.0, 0.0)
        c.setPhysicsEngineParameter(
            fixedTimeStep=p.timestep / self.substeps,
            numSubSteps=0,
            numSolverIterations=self.solver_iterations,
            deterministicOverlappingPairs=1,
        )

    def _shape(self, vertices: np.ndarray) -> int:
        s = self._c.createCollisionShape(self._pb.GEOM_MESH, vertices=np.asarray(vertices, float).tolist())
        if s < 0:
            raise RuntimeError("PyBullet refused a convex hull")
        return s

    def _build_hand(self) -> int:
        if self.gripper.linkage:
            return self._build_linkage_hand()
        c, pb = self._c, self._pb
        p = self.protocol
        shapes = [-1, self._shape(self._hand_v), self._shape(self._left_v), self._shape(self._right_v)]
        q0 = [0.0, 0.0, 0.0, 1.0]
        hand = c.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            basePosition=[0.0, 0.0, 0.0],
            baseOrientation=q0,
            linkMasses=[1e-3, self.gripper.hand_mass, self._finger_mass, self._finger_mass],
            linkCollisionShapeIndices=shapes,
            linkVisualShapeIndices=[-1] * 4,
            linkPositions=[[0, 0, 0], [0, 0, p.rotation_pivot_z], [0, 0, self._finger_z], [0, 0, self._finger_z]],
            linkOrientations=[q0] * 4,
            linkInertialFramePositions=[[0, 0, 0], self._hand_com.tolist(), self._left_com.tolist(), self._right_com.tolist()],
            linkInertialFrameOrientations=[q0] * 4,
            linkParentIndices=[0, 1, 2, 2],  # 0 = base, i + 1 = link i
            linkJointTypes=[pb.JOINT_PRISMATIC, pb.JOINT_REVOLUTE, pb.JOINT_PRISMATIC, pb.JOINT_PRISMATIC],
            linkJointAxis=[[0, 0, 1], [1, 0, 0], [1, 0, 0], [-1, 0, 0]],
        )
        inertias = [[1e-6] * 3, self._hand_I.tolist(), self._finger_I.tolist(), self._finger_I.tolist()]
        c.changeDynamics(hand, -1, linearDamping=0.0, angularDamping=0.0)  # whole multibody
        for link in range(4):
            c.changeDynamics(
                hand,
                link,
                localInertiaDiagonal=inertias[link],
                lateralFriction=1.0,
                spinningFriction=0.0,
                rollingFriction=0.0,
                restitution=0.0,
                frictionAnchor=self.friction_anchor,
            )
        for link in (_LEFT, _RIGHT):
            c.changeDynamics(hand, link, jointLowerLimit=0.0, jointUpperLimit=self.gripper.max_finger, jointLimitForce=1e4)
            c.resetJointState(hand, link, self.gripper.max_finger, 0.0)
        gear = c.createConstraint(hand, _LEFT, hand, _RIGHT, pb.JOINT_GEAR, [1, 0, 0], [0, 0, 0], [0, 0, 0])
        c.changeConstraint(gear, gearRatio=-1.0, maxForce=1e4, erp=0.2)
        # Hold the hand still and the fingers open until a stage drives them.
        c.setJointMotorControlArray(
            hand, [_Z, _HAND], pb.POSITION_CONTROL, targetPositions=[0.0, 0.0], targetVelocities=[0.0, 0.0],
            forces=[_SERVO_FORCE] * 2, positionGains=[1.0, 1.0], velocityGains=[1.0, 1.0],
        )
        c.setJointMotorControlArray(hand, [_LEFT, _RIGHT], pb.VELOCITY_CONTROL, targetVelocities=[0.0, 0.0], forces=[0.0, 0.0])
        return hand

    def _build_linkage_hand(self) -> int:
        """The hand of a parallel-linkage gripper: links shake_z, hand, knuckle left/right (hinges
        about ±y at the pivots), finger left/right (hinges at the cranks' ends); gear constraints
        tie the knuckles together and each finger to its knuckle (counter-rotating)."""
        c, pb = self._c, self._pb
        p, gs = self.protocol, self.gripper
        kshape = [-1 if v is None else self._shape(v) for v in self._knuckle_v]
        shapes = [-1, self._shape(self._hand_v), kshape[0], self._shape(self._left_v), kshape[1], self._shape(self._right_v)]
        q0 = [0.0, 0.0, 0.0, 1.0]
        kcom = [(0.5 * c0).tolist() for c0 in self._c0]
        hand = c.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            basePosition=[0.0, 0.0, 0.0],
            baseOrientation=q0,
            linkMasses=[1e-3, gs.hand_mass, self._knuckle_mass, self._finger_mass, self._knuckle_mass, self._finger_mass],
            linkCollisionShapeIndices=shapes,
            linkVisualShapeIndices=[-1] * 6,
            linkPositions=[[0, 0, 0], [0, 0, p.rotation_pivot_z], self._pivots[0].tolist(), self._c0[0].tolist(),
                           self._pivots[1].tolist(), self._c0[1].tolist()],
            linkOrientations=[q0] * 6,
            linkInertialFramePositions=[[0, 0, 0], self._hand_com.tolist(), kcom[0], self._left_com.tolist(),
                                        kcom[1], self._right_com.tolist()],
            linkInertialFrameOrientations=[q0] * 6,
            linkParentIndices=[0, 1, 2, 3, 2, 5],  # 0 = base, i + 1 = link i
            linkJointTypes=[pb.JOINT_PRISMATIC, pb.JOINT_REVOLUTE] + [pb.JOINT_REVOLUTE] * 4,
            linkJointAxis=[[0, 0, 1], [1, 0, 0], [0, 1, 0], [0, 1, 0], [0, -1, 0], [0, -1, 0]],
        )
        inertias = [[1e-6] * 3, self._hand_I.tolist(), self._knuckle_I.tolist(), self._finger_I.tolist(),
                    self._knuckle_I.tolist(), self._finger_I.tolist()]
        c.changeDynamics(hand, -1, linearDamping=0.0, angularDamping=0.0)
        for link in range(6):
            c.changeDynamics(hand, link, localInertiaDiagonal=inertias[link], lateralFriction=1.0, spinningFriction=0.0,
                             rollingFriction=0.0, restitution=0.0, frictionAnchor=self.friction_anchor)
        qmax = gs.max_finger
        for link in self._drive:
            c.changeDynamics(hand, link, jointLowerLimit=0.0, jointUpperLimit=qmax, jointLimitForce=1e4)
            c.resetJointState(hand, link, qmax, 0.0)
        for link in self._distal:
            c.resetJointState(hand, link, -qmax, 0.0)
        for a, b_, ratio in ((2, 4, -1.0), (2, 3, 1.0), (4, 5, 1.0)):
            gear = c.createConstraint(hand, a, hand, b_, pb.JOINT_GEAR, [0, 1, 0], [0, 0, 0], [0, 0, 0])
            c.changeConstraint(gear, gearRatio=ratio, maxForce=1e4, erp=0.2)
        c.setJointMotorControlArray(
            hand, [_Z, _HAND], pb.POSITION_CONTROL, targetPositions=[0.0, 0.0], targetVelocities=[0.0, 0.0],
            forces=[_SERVO_FORCE] * 2, positionGains=[1.0, 1.0], velocityGains=[1.0, 1.0],
        )
        c.setJointMotorControlArray(hand, [2, 3, 4, 5], pb.VELOCITY_CONTROL, targetVelocities=[0.0] * 4, forces=[0.0] * 4)
        return hand

    def _build_object(self, friction_factor: float = 1.0, mass_factor: float = 1.0) -> tuple[int, int]:
        c = self._c
        p, obj = self.protocol, self.obj
        shapes = [self._shape(v) for v in self._parts_P]
        nl = len(shapes) - 1
        q0 = [0.0, 0.0, 0.0, 1.0]
        body = c.createMultiBody(
            baseMass=obj.mass * mass_factor,
            baseCollisionShapeIndex=shapes[0],
            basePosition=[0.0, 0.0, 50.0],  # out of the way until placed
            baseOrientation=q0,
            linkMasses=[1e-9] * nl,
            linkCollisionShapeIndices=shapes[1:],
            linkVisualShapeIndices=[-1] * nl,
            linkPositions=[[0, 0, 0]] * nl,
            linkOrientations=[q0] * nl,
            linkInertialFramePositions=[[0, 0, 0]] * nl,
            linkInertialFrameOrientations=[q0] * nl,
            linkParentIndices=[0] * nl,
            linkJointTypes=[self._pb.JOINT_FIXED] * nl,
            linkJointAxis=[[0, 0, 1]] * nl,
        )
        mu = obj.friction * friction_factor
        c.changeDynamics(body, -1, linearDamping=0.0, angularDamping=0.0)  # whole multibody
        for link in range(-1, nl):
            inertia = self._obj_I * mass_factor if link == -1 else np.full(3, 1e-12)
            c.changeDynamics(
                body,
                link,
                localInertiaDiagonal=inertia.tolist(),
                lateralFriction=mu,
                spinningFriction=p.torsional_friction,
                rollingFriction=p.rolling_friction,
                restitution=0.0,
                frictionAnchor=self.friction_anchor,
            )
        return body, nl

    def _build(self, friction_factor: float = 1.0, mass_factor: float = 1.0) -> _Built:
        self._setup_world()
        hand = self._build_hand()
        body, nl = self._build_object(friction_factor, mass_factor)
        b = _Built(hand, body, nl)
        if not self._checked:
            # getDynamicsInfo reports the margin of base colliders only (links read 0); the tests
            # check link distances directly.
            margins = {round(self.dynamics(b)["object/-1"]["margin"], 9)}
            if margins != {self.margin}:
                raise RuntimeError(f"PyBullet gave collision margins {margins}, the hulls were eroded by {self.margin}")
            self._checked = True
        return b

    def dynamics(self, b: _Built | None = None, *, friction_factor: float = 1.0, mass_factor: float = 1.0) -> dict:
        """What PyBullet holds for every link (``hand/<i>``, ``object/<i>``; -1 = base): mass,
        friction, inertia, margin, in a world built for a trial with the given DR factors.

        A check that the settings reached the engine: PyBullet's ``changeDynamics`` silently applies
        a whole call to the base when it names a base-only property (damping, margin) for a link.
        """
        c = self._c
        if b is None:
            b = self._build(friction_factor, mass_factor)
            self._query = None
        out = {}
        for name, body, links in (("hand", b.hand, range(-1, 6 if self.gripper.linkage else 4)),
                                  ("object", b.obj, range(-1, b.n_obj_links))):
            for link in links:
                d = c.getDynamicsInfo(body, link)
                out[f"{name}/{link}"] = {
                    "mass": d[0],
                    "lateral_friction": d[1],
                    "inertia": tuple(d[2]),
                    "rolling_friction": d[6],
                    "spinning_friction": d[7],
                    "margin": d[11],
                }
        return out

    def _place(self, b: _Built, pose: np.ndarray) -> None:
        """Put the object's base (frame P) where ``T_object_gripper = pose`` puts it, at rest."""
        T_G_P = np.linalg.inv(pose) @ self._T_obj_P
        quat = Rotation.from_matrix(T_G_P[:3, :3]).as_quat()  # xyzw
        self._c.resetBasePositionAndOrientation(b.obj, T_G_P[:3, 3].tolist(), quat.tolist())
        self._c.resetBaseVelocity(b.obj, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])

    # ------------------------------------------------------------------ queries
    def _penetrates_world(self, b: _Built) -> bool:
        tol = -self.protocol.penetration_tol
        pts = self._c.getClosestPoints(b.hand, b.obj, 0.0)
        return any(pt[8] < tol for pt in pts)

    def _penetrates(self, poses: np.ndarray) -> np.ndarray:
        if self._query is None:
            self._query = self._build()
        out = np.zeros(len(poses), dtype=bool)
        for i, T in enumerate(poses):
            self._place(self._query, T)
            out[i] = self._penetrates_world(self._query)
        return out

    def collides(self, poses: np.ndarray) -> np.ndarray:
        """Collision query only: True where the open hand at ``T_object_gripper`` penetrates the object."""
        poses = check_poses(poses)
        self._query = None  # any world left by a trial is rebuilt
        return self._penetrates(poses)

    def _finger_contacts(self, b: _Built) -> tuple[bool, bool]:
        d = self.protocol.contact_dist
        c = self._c
        left = bool(c.getClosestPoints(b.obj, b.hand, d, linkIndexB=self._left))
        right = bool(c.getClosestPoints(b.obj, b.hand, d, linkIndexB=self._right))
        return left, right

    # ------------------------------------------------------------------ trial
    def _pose_in_hand(self, b: _Built) -> np.ndarray:
        """``[R | p]`` (3,4) of the object's base frame in the hand link's frame (m), for :func:`slip`.

        The hand link's frame sits at the rotation pivot; shifting it back to the gripper frame's
        origin makes the pad centre ``(0, 0, TCP_Z)``, as in MuJoCo."""
        c = self._c
        hand = c.getLinkState(b.hand, _HAND, computeForwardKinematics=1)
        pos, orn = c.getBasePositionAndOrientation(b.obj)
        # getLinkState: [4] worldLinkFramePosition, [5] worldLinkFrameOrientation (xyzw).
        Rh = np.array(c.getMatrixFromQuaternion(hand[5])).reshape(3, 3)
        Ro = np.array(c.getMatrixFromQuaternion(orn)).reshape(3, 3)
        out = np.empty((3, 4))
        out[:, :3] = Rh.T @ Ro
        out[:, 3] = Rh.T @ (np.asarray(pos) - np.asarray(hand[4])) + [0.0, 0.0, self.protocol.rotation_pivot_z]
        return out

    def _approach(self, b: _Built) -> None:
        """Skip the fingers' free travel (as ``Evaluator._approach``): conservative advancement on
        exact distances to ``approach_gap`` before first contact, then terminal closing speed."""
        c, p = self._c, self.protocol
        gs = self.gripper

        def nearest(q: float) -> tuple[float | None, float | None]:
            for link in self._drive:
                c.resetJointState(b.hand, link, q, 0.0)
            for link in self._distal:
                c.resetJointState(b.hand, link, -q, 0.0)
            pts = []
            for link in (self._left, self._right):
                pts += c.getClosestPoints(b.obj, b.hand, gs.max_opening, linkIndexB=link)
            kpts = []
            if gs.linkage and gs.knuckle_reach > 0:
                for link in self._drive:
                    kpts += c.getClosestPoints(b.obj, b.hand, gs.knuckle_reach * gs.max_finger, linkIndexB=link)
            return (min(pt[8] for pt in pts) if pts else None, min(pt[8] for pt in kpts) if kpts else None)

        q = gs.advance(nearest, p.approach_gap)
        v = 0.5 * self.gripper.speed(p) / self._crank
        for link in self._drive:
            c.resetJointState(b.hand, link, q, -v)
        for link in self._distal:
            c.resetJointState(b.hand, link, -q, v)

    def _close(self, b: _Built) -> int:
        """The closing stage; returns the protocol steps it took."""
        c, p = self._c, self.protocol
        sub = self.substeps
        if p.close_check <= 0:
            for _ in range(p.close_steps * sub):
                c.stepSimulation()
            return p.close_steps
        self._approach(b)
        chunk, nmax, done = p.steps(p.close_check), p.steps(p.close_time), 0
        while done < nmax:
            k = min(chunk, nmax - done)
            for _ in range(k * sub):
                c.stepSimulation()
            done += k
            speed = max(abs(c.getJointState(b.hand, link)[1]) for link in self._drive) * self._crank
            if speed < 1e-3:  # at rest on the object, or shut on nothing
                break
        settle = p.steps(p.settle_time)
        for _ in range(settle * sub):
            c.stepSimulation()
        return done + settle

    def _trial(self, pose: np.ndarray, friction_factor: float = 1.0, mass_factor: float = 1.0,
               weight: np.ndarray | None = None) -> tuple[bool, bool, int, int, dict]:
        """One full trial from a fresh world: touched, success, fitness, protocol steps, timings.

        ``weight``: the object's weight (N, world frame) during the shakes, None = no gravity; it
        is applied at the centre of mass at every substep (PyBullet clears external forces after
        each step), so only the object feels gravity, as in MuJoCo.
        """
        c, pb, p = self._c, self._pb, self.protocol
        tim = {"build": 0.0, "close": 0.0, "shake_z": 0.0, "shake_rx": 0.0, "contacts": 0.0}
        t0 = time.perf_counter()
        self._query = None
        b = self._build(friction_factor, mass_factor)
        self._place(b, pose)
        t1 = time.perf_counter()
        tim["build"] += t1 - t0
        v = 0.5 * self.gripper.speed(p) / self._crank
        c.setJointMotorControlArray(  # a crank's torque limit = pad force × crank length
            b.hand, list(self._drive), pb.VELOCITY_CONTROL, targetVelocities=[-v, -v],
            forces=[self.gripper.force(p) * self._crank] * 2
        )
        steps = self._close(b)
        t2 = time.perf_counter()
        left, right = self._finger_contacts(b)
        pose0 = self._pose_in_hand(b)[None] if p.hold_max_slip > 0 else None
        tim["close"] += t2 - t1
        tim["contacts"] += time.perf_counter() - t2
        touched, success = left or right, left and right
        fitness = 0
        if not success:
            return touched, success, fitness, steps, tim
        sub = self.substeps
        force = None if weight is None else [float(x) for x in weight]

        def step(joint: int, ref: float) -> None:
            c.setJointMotorControl2(
                b.hand, joint, pb.POSITION_CONTROL, targetPosition=float(ref), targetVelocity=0.0,
                force=_SERVO_FORCE, positionGain=1.0, velocityGain=1.0,
            )
            if force is not None:
                pos, _ = c.getBasePositionAndOrientation(b.obj)
                c.applyExternalForce(b.obj, -1, force, pos, pb.WORLD_FRAME)
            c.stepSimulation()

        # The protocol's checks (the last at each stage's end); out at the first one failed.
        checks = max(1, int(p.shake_checks))
        shake_bounds = np.linspace(0, p.shake_steps, checks + 1).round().astype(int)
        for stage, joint, amp in (("shake_z", _Z, p.shake_distance), ("shake_rx", _HAND, p.shake_angle)):
            refs = amp * self._profile
            segments = [(refs[a * sub : b_ * sub], int(b_ - a)) for a, b_ in zip(shake_bounds[:-1], shake_bounds[1:]) if b_ > a]
            if stage == "shake_z" and p.hold_steps:
                hb = np.linspace(0, p.hold_steps, max(1, p.hold_checks) + 1).round().astype(int)
                segments = [(np.zeros((b_ - a) * sub), int(b_ - a)) for a, b_ in zip(hb[:-1], hb[1:]) if b_ > a] + segments
            held = True
            for seg, nsteps in segments:
                t1 = time.perf_counter()
                for ref in seg:
                    step(joint, ref)
                steps += nsteps
                t2 = time.perf_counter()
                held = all(self._finger_contacts(b))
                if held and pose0 is not None:
                    held = float(slip(pose0, self._pose_in_hand(b)[None], self.gripper.tcp_z)[0]) <= p.hold_max_slip
                tim[stage] += t2 - t1
                tim["contacts"] += time.perf_counter() - t2
                if not held:
                    break
            if not held:
                break
            fitness += 1
        return touched, success, fitness, steps, tim

    def weights(self, poses: np.ndarray, mass_factor: np.ndarray | float = 1.0) -> np.ndarray | None:
        """The object's weight (N) in the trial's world frame for each ``T_object_gripper``; None without gravity."""
        return object_weights(self.protocol, self.obj.mass, poses, mass_factor)

    # ------------------------------------------------------------------ public
    @property
    def label_rule(self) -> RobustRule:
        """The robust label's rule: the protocol's, with k = ``robust_k`` under k-of-k (docs/protocols.md)."""
        return self.protocol.label_rule(self.robust_k)

    def evaluate(self, poses: np.ndarray, *, seed: int = 0, dr_trials: int | None = None) -> TrialResults:
        """Run the full protocol on each ``T_object_gripper`` in ``poses`` (N,4,4); see ``Evaluator.evaluate``."""
        poses, ndr = prepare_batch(poses, dr_trials, self.protocol)
        n = len(poses)
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        self._query = None
        invalid = self._penetrates(poses)
        timings["collision"] = time.perf_counter() - t0
        valid = ~invalid
        touched, success, fitness, steps = blank_outcomes(n)

        def add(tim: dict) -> None:
            for k, v in tim.items():
                timings[k] = timings.get(k, 0.0) + v

        w = self.weights(poses)
        for i in np.flatnonzero(valid):
            touched[i], success[i], fitness[i], steps[i], tim = self._trial(poses[i], weight=None if w is None else w[i])
            add(tim)
        return with_retrials(self.retrials, poses, valid, touched, success, fitness, steps,
                             seed=seed, ndr=ndr, rule=self.label_rule, timings=timings)

    def perturbed_poses(self, poses: np.ndarray, seed: int, ndr: int, first: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(n, ndr, 4, 4) perturbed ``T_object_gripper`` and the friction and mass factors (n, ndr)
        of re-trials ``first .. first+ndr-1``.

        The object is turned about its centre of mass and shifted, in the gripper frame, exactly as
        ``Evaluator.retrials`` does, with the same noise streams.
        """
        n = len(poses)
        pert = dr_perturbations(pose_keys(poses), seed, ndr, self.protocol, first)
        com = self.obj.com
        out = np.empty((n, ndr, 4, 4))
        for i in range(n):
            T_G_obj = np.linalg.inv(poses[i])
            R, pos = T_G_obj[:3, :3], T_G_obj[:3, 3]
            com_w = pos + R @ com
            for j in range(ndr):
                R2 = pert.rotations[i, j] @ R
                T2 = np.eye(4)
                T2[:3, :3] = R2
                T2[:3, 3] = com_w + pert.positions[i, j] - R2 @ com
                out[i, j] = np.linalg.inv(T2)
        return out, pert.friction, pert.mass

    def retrials(self, poses: np.ndarray, seed: int, ndr: int, first: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(n, ndr) holds (both shakes survived) and (n,) steps spent, for perturbed copies of each
        pose (re-trials ``first .. first+ndr-1``)."""
        n = len(poses)
        pp, fr, ma = self.perturbed_poses(poses, seed, ndr, first)
        flat = pp.reshape(n * ndr, 4, 4)
        self._query = None
        pen = self._penetrates(flat)
        holds = np.zeros(n * ndr, bool)
        steps = np.zeros(n * ndr, np.int64)
        for k in np.flatnonzero(~pen):
            i, j = divmod(int(k), ndr)
            w = self.weights(poses[i : i + 1], ma[i, j])
            _, _, fit, stp, _ = self._trial(flat[k], fr[i, j], ma[i, j], None if w is None else w[0])
            holds[k] = fit == 2
            steps[k] = stp
        return holds.reshape(n, ndr), steps.reshape(n, ndr).sum(axis=1)


def agreement(mujoco_results: TrialResults, pybullet_results: TrialResults) -> dict:
    """How often two engines give the same labels on the same poses.

    Returns ``n``, the fractions of equal ``valid``, ``touched``, ``success``, ``fitness`` and
    ``robust`` labels, and for valid/success/robust the confusion counts keyed ``"mj{a}_pb{b}"``
    (``mj1_pb0``: MuJoCo says 1, PyBullet 0), plus Cohen's kappa of ``success`` and ``robust``
    (:func:`qdgset.sim.metrics.confusion`; NaN when undefined).
    """
    a, b = mujoco_results, pybullet_results
    if len(a) != len(b):
        raise ConfigError(f"results of different lengths: {len(a)} and {len(b)}")
    n = len(a)
    out: dict = {"n": n}
    for name in ("valid", "touched", "success", "fitness", "robust"):
        x = np.asarray(getattr(a, name)).astype(int)
        y = np.asarray(getattr(b, name)).astype(int)
        out[name] = float(np.mean(x == y)) if n else float("nan")
        if name in ("valid", "success", "robust"):
            out[f"{name}_confusion"] = {
                f"mj{i}_pb{j}": int(np.sum((x == i) & (y == j))) for i in (0, 1) for j in (0, 1)
            }
    for name in ("success", "robust"):
        out[f"{name}_kappa"] = confusion(getattr(b, name), getattr(a, name))["kappa"]
    return out
