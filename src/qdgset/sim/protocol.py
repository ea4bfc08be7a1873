"""Named, versioned trial protocols: every setting that changes a label lives here.

A protocol is stored with every result (``run/protocol`` holds its name@version and the full
settings as JSON), so that labels can always be traced to the physics that produced them.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from qdgset.errors import ConfigError
from qdgset.sim.label import RobustRule

#: The robust label's settings (added with @4; not written for k-of-k protocols).
_LABEL_KEYS = ("robust_rule", "robust_p0", "robust_confidence", "robust_prior", "robust_futility", "robust_max_trials")


@dataclass(frozen=True)
class Protocol:
    """Settings of the grasp trial (SI units; times in seconds, angles in radians).

    Timeline of one trial (docs/protocols.md has each setting's reason and measured effect); the
    hand is kinematically driven, the object a free rigid body:

    1. collision query with the hand open (``penetration_tol``): penetration → invalid, no stepping;
       an object outside the volume the fingers sweep → closes on air, no stepping either;
    2. closing: a constant force ``grasp_force`` per finger, joint damping bounding the free closing
       speed to ``close_speed`` (opening-width rate). @1: for ``close_time + settle_time``. @2, @3
       (``close_check`` > 0): from just before first contact until both fingers touch and rest,
       then ``settle_time``; no gravity while closing (the object rests on its support);
       touch/success are read from the contacts afterwards;
    3. shake 1: gravity on when ``gravity`` > 0; the lift, a static hold of ``hold_time`` (@2 only;
       @3 has none, its gravity acts from the start of the shake), then the hand moves
       ``+shake_distance`` along its approach axis and back, then ``-shake_distance`` and back in
       ``shake_time`` (cosine profile, zero velocity at the ends);
    4. shake 2, ``shake_time``: the same with a rotation of ``±shake_angle`` about the hand's x axis
       through the point ``(0, 0, rotation_pivot_z)`` of the gripper frame;
    the object is held through a stage when both fingers touch it at each of ``shake_checks``
    evenly spaced checks (the last at the end) and, with ``hold_max_slip`` > 0, the point of the
    object that sat at the pad centre after closing is still within that distance of the pad
    centre (slip along the pads; a pivot about the pads' axis does not count); a trial stops at the
    first check it fails.
    """

    name: str = "qdg-shake"
    version: int = 1
    # 1 ms: labels agree with a 0.5 ms run (98.7% on robust, tennis ball); at 2 ms grasps creep out of
    # the fingers about twice as fast and 6-19% of robust labels flip (qdgset bench trial).
    timestep: float = 0.001
    close_time: float = 0.2
    settle_time: float = 0.04
    shake_time: float = 0.8
    shake_distance: float = 0.2
    shake_angle: float = 0.7853981633974483
    rotation_pivot_z: float = 0.0
    # Contacts are checked this many times per shake; a grasp that has lost a finger is out then.
    shake_checks: int = 4
    grasp_force: float = 70.0
    close_speed: float = 0.4  # opening-width rate while closing (m/s; 0.2 m/s per finger)
    # Reflected inertia of the finger drive (motor rotor through the gearbox), kg per finger joint.
    finger_armature: float = 1.0
    hand_kp: float = 50000.0
    hand_damping_ratio: float = 1.0
    penetration_tol: float = 0.0005
    contact_dist: float = 0.001
    torsional_friction: float = 0.005
    rolling_friction: float = 0.0001
    # Stiff contacts: a light object squeezed with 70 N sinks ~5 mm into the fingers with MuJoCo's
    # default softness and then slides out of the grip; this keeps penetration under 0.5 mm.
    solref_timeconst: float = 0.008
    solref_dampratio: float = 1.0
    solimp_dmin: float = 0.99
    solimp_dmax: float = 0.9999
    noslip_iterations: int = 0
    cone: str = "elliptic"
    impratio: float = 10.0  # elliptic cones + impratio stop the slow frictional creep of soft contacts
    # Domain randomisation: re-trials of each success with perturbed pose, friction and mass.
    dr_trials: int = 10
    dr_position_sigma: float = 0.005
    dr_orientation_sigma: float = 0.0873  # 5° std of the rotation angle, axis uniform
    dr_friction_range: tuple[float, float] = (0.5, 1.2)  # multiplies the object's friction
    dr_mass_range: tuple[float, float] = (0.7, 1.3)  # multiplies the object's mass
    # ---- settings added with qdg-shake@2; their defaults reproduce qdg-shake@1 exactly ----
    # Contact margin of the geoms the solver sees (m). @1 used contact_dist here, which made the
    # contacts push 1 mm before the surfaces touched (MuJoCo 4.0, as pinned, adds both geoms' margins and makes
    # every contact inside them active); 0 = forces only where surfaces really touch. Touch checks
    # always use contact_dist, on a separate copy of the model.
    solver_margin: float = 0.001
    # Gravity acting on the object during the shakes (m/s², 0 = none), along ``gravity_dir`` given in
    # ``gravity_frame``: "object" (the mesh frame, i.e. the object resting in its file's pose) or
    # "gripper" (the hand's frame at the start of the trial). Never during closing: the object rests
    # on its support while the fingers close, as on a table.
    gravity: float = 0.0
    gravity_frame: str = "object"
    gravity_dir: tuple[float, float, float] = (0.0, 0.0, -1.0)
    # A static hold under gravity before shake 1 (s): the lift.
    hold_time: float = 0.0
    # Hold criterion on slip: at every check the object point that sat at the pad centre after
    # closing must stay within this distance (m) of the pad centre (0 = contact only, as @1).
    hold_max_slip: float = 0.0
    # Checks after the lift (per stage, like shake_checks).
    hold_checks: int = 1
    # Closing, event-driven (0 = @1's fixed close_time + settle_time). The fingers' free travel is
    # skipped: they start ``approach_gap`` (m) before their first contact with the object (found by
    # conservative advancement on exact distances), already at their terminal closing speed
    # (reached within ~1 ms from rest: armature / damping). Then closing runs in chunks of
    # ``close_check`` (s) and ends, followed by settle_time, once the fingers have stopped (speed
    # under 1 mm/s: resting on the object, or shut on nothing), or after close_time at the latest.
    approach_gap: float = 0.0
    close_check: float = 0.0
    # MuJoCo solver and convex-collision settings (its defaults in @1).
    solver_iterations: int = 100
    solver_tolerance: float = 1e-8
    ccd_iterations: int = 35
    # MuJoCo's multi-point convex collision (flag multiccd): flat-on-flat contacts get several
    # points across the patch instead of one, so a pad resists a twist through friction spread over
    # its area, as a real pad (and Bullet's contact manifold) does.
    multiccd: bool = False
    # PyBullet engine: friction anchors (Bullet's sticky contact points). @1 needed them against the
    # static-friction creep of its long shakes; with @2's short shakes they make Bullet hold wedge
    # grasps at the limit of the friction cone that MuJoCo (and a rigid-body analysis) drops.
    bullet_friction_anchor: bool = True
    extra: dict = field(default_factory=dict)
    # ---- the robust label (qdgset.sim.label, docs/protocols.md "The robust label"), from @4 ----
    # "k-of-k": robust = the first k re-trials all held (k is the caller's robust_k; @1-@3);
    # "bayes": robust = P(hold probability >= robust_p0 | re-trials) >= robust_confidence under a
    # Beta(robust_prior) prior, decided sequentially; given up below robust_futility or after
    # robust_max_trials re-trials. Left out of the JSON of k-of-k protocols, so @1-@3's records
    # are what they always were.
    robust_rule: str = "k-of-k"
    robust_p0: float = 0.8
    robust_confidence: float = 0.9
    robust_prior: tuple[float, float] = (0.5, 0.5)
    robust_futility: float = 0.05
    robust_max_trials: int = 20

    @property
    def id(self) -> str:
        """``name@version``, the value written to ``run/protocol``."""
        return f"{self.name}@{self.version}"

    def steps(self, seconds: float) -> int:
        """Whole number of timesteps covering ``seconds``."""
        return max(1, int(round(seconds / self.timestep)))

    @property
    def close_steps(self) -> int:
        return self.steps(self.close_time + self.settle_time)

    @property
    def shake_steps(self) -> int:
        return self.steps(self.shake_time)

    @property
    def hold_steps(self) -> int:
        return self.steps(self.hold_time) if self.hold_time > 0 else 0

    @property
    def full_steps(self) -> int:
        """Timesteps of a trial that holds through both shakes."""
        return self.close_steps + self.hold_steps + 2 * self.shake_steps

    def gravity_vector(self, R_object_gripper: np.ndarray) -> np.ndarray:
        """Gravity (m/s²) in the gripper frame at the start of a trial, one row per rotation (n,3,3)."""
        R = np.asarray(R_object_gripper, dtype=float).reshape(-1, 3, 3)
        g = np.asarray(self.gravity_dir, dtype=float)
        g = self.gravity * g / np.linalg.norm(g)
        if self.gravity_frame == "gripper":
            return np.repeat(g[None], len(R), axis=0)
        # object frame: g_G = R_G_obj g_obj = R_obj_G^T g_obj
        return np.einsum("nji,j->ni", R, g)

    def validate(self) -> "Protocol":
        """Raise ConfigError on settings no trial can run with; return self."""
        if self.timestep <= 0 or self.close_time <= 0 or self.shake_time <= 0:
            raise ConfigError(f"protocol {self.id}: timestep, close_time and shake_time must be positive")
        if self.gravity_frame not in ("object", "gripper"):
            raise ConfigError(f"protocol {self.id}: gravity_frame must be 'object' or 'gripper', got {self.gravity_frame!r}")
        if self.robust_rule != "k-of-k":
            self.label_rule()  # raises ConfigError on p0 / confidence outside (0, 1) and the like
        if min(self.gravity, self.hold_max_slip, self.solver_margin, self.hold_time, self.approach_gap, self.close_check) < 0:
            raise ConfigError(f"protocol {self.id}: gravity, hold_time, hold_max_slip, solver_margin, approach_gap and close_check must be ≥ 0")
        return self

    def label_rule(self, robust_k: int | None = None) -> RobustRule:
        """The robust label's rule under this protocol; ``robust_k`` is k of a k-of-k rule (default
        3); a sequential rule takes every setting from the protocol and ignores it."""
        if self.robust_rule == "k-of-k":
            return RobustRule(kind="k-of-k", k=3 if robust_k is None else int(robust_k))
        cap = self.robust_max_trials
        return RobustRule(kind=self.robust_rule, p0=float(self.robust_p0), confidence=float(self.robust_confidence),
                          prior_a=float(self.robust_prior[0]), prior_b=float(self.robust_prior[1]),
                          futility=float(self.robust_futility), max_trials=cap)

    def to_json(self) -> str:
        d = asdict(self)
        if self.robust_rule == "k-of-k":
            for key in _LABEL_KEYS:
                d.pop(key)
        return json.dumps(d, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "Protocol":
        d = json.loads(text)
        for key in ("dr_friction_range", "dr_mass_range", "gravity_dir", "robust_prior"):
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)

    def with_(self, **changes) -> "Protocol":
        """A copy with some settings changed (bump ``version`` or rename when labels change)."""
        return replace(self, **changes)


#: qdg-shake@1: the QDG-6DoF reference trial, unchanged (for reproducing the paper's figures).
QDG_SHAKE_1 = Protocol()

#: qdg-shake@2 (see docs/protocols.md for every choice and its measured effect).
QDG_SHAKE_2 = Protocol(
    version=2,
    solver_margin=0.0,
    solref_timeconst=0.004,
    noslip_iterations=5,
    multiccd=True,
    bullet_friction_anchor=False,
    torsional_friction=0.002,
    close_speed=0.1,
    close_time=0.8,
    settle_time=0.02,
    approach_gap=0.001,
    close_check=0.02,
    gravity=9.81,
    gravity_frame="object",
    hold_time=0.05,
    shake_time=0.25,
    shake_distance=0.0208,
    shake_angle=0.2727,
)

#: qdg-shake@3: @2's physics for fewer steps (docs/protocols.md, "@3"): no separate static lift
#: (gravity acts from the start of shake 1, whose first check comes 62.5 ms in), 10 ms of settling
#: and a rest check every 10 ms while closing. Robust labels agree with @2's at kappa 0.997-1.000
#: on the five YCB objects (2,000 poses each, k = 3); a held trial takes 904 instead of 980 steps
#: on the YCB mug.
QDG_SHAKE_3 = QDG_SHAKE_2.with_(version=3, hold_time=0.0, settle_time=0.01, close_check=0.01)

#: qdg-shake@4: @3's trial, bit for bit, with the robust label that holds on re-test
#: (docs/protocols.md, "The robust label"): robust = the hold probability under the randomised
#: re-trials is at least 0.8 with posterior probability 0.9, decided by a sequential test that stops
#: as soon as it is decided (under this prior a drop before the 11th re-trial ends it, 11 straight
#: holds decide it; a search refits the prior's mean to its own object). The prior, Beta(3.1, 1.4),
#: is the beta-binomial fit to 20 fresh re-trials of 1,084 grasps that survived both shakes in the
#: default search on the YCB mug and Rubik's cube; evaluate runs the cap, 15 re-trials.
QDG_SHAKE_4 = QDG_SHAKE_3.with_(version=4, robust_rule="bayes", robust_prior=(3.1, 1.4), robust_max_trials=15,
                                dr_trials=15)

#: Every protocol by ``name@version``; a bare name means its latest version.
PROTOCOLS: dict[str, Protocol] = {}
for _p in (
    QDG_SHAKE_1,
    QDG_SHAKE_2,
    # The same trials at half the timestep: the reference for checking that labels do not depend on dt.
    QDG_SHAKE_1.with_(name="qdg-shake-fine", timestep=QDG_SHAKE_1.timestep / 2),
    # Twice the default timestep: about twice as fast, but labels move (robust agreement with the
    # default measured at 0.81-0.94 on YCB objects): for quick exploration only.
    QDG_SHAKE_1.with_(name="qdg-shake-fast", timestep=2 * QDG_SHAKE_1.timestep),
    QDG_SHAKE_2.with_(name="qdg-shake-fine", timestep=QDG_SHAKE_2.timestep / 2),
    # @2 at 2 ms: its held grasps slip out more often than at 1 ms (robust kappa against 1 ms
    # measured at 0.2-0.8 on the YCB tennis ball and mug): quick exploration only.
    QDG_SHAKE_2.with_(name="qdg-shake-fast", timestep=2 * QDG_SHAKE_2.timestep),
    QDG_SHAKE_3,
    QDG_SHAKE_3.with_(name="qdg-shake-fine", timestep=QDG_SHAKE_3.timestep / 2),
    QDG_SHAKE_3.with_(name="qdg-shake-fast", timestep=2 * QDG_SHAKE_3.timestep),
    QDG_SHAKE_4,
    QDG_SHAKE_4.with_(name="qdg-shake-fine", timestep=QDG_SHAKE_4.timestep / 2),
    QDG_SHAKE_4.with_(name="qdg-shake-fast", timestep=2 * QDG_SHAKE_4.timestep),
):
    PROTOCOLS[_p.id] = _p
LATEST: dict[str, Protocol] = {}
for _p in PROTOCOLS.values():
    if _p.name not in LATEST or LATEST[_p.name].version < _p.version:
        LATEST[_p.name] = _p

#: The protocol every command uses unless told otherwise (``name@version``, so that a later
#: version never silently changes what a stored configuration means).
DEFAULT_PROTOCOL = QDG_SHAKE_4.id


def get_protocol(name: str | Protocol) -> Protocol:
    """Look a protocol up by name (``qdg-shake``) or ``name@version``; a Protocol passes through."""
    if isinstance(name, Protocol):
        return name
    base, _, version = str(name).strip().partition("@")
    if base not in LATEST:
        raise ConfigError(f"unknown protocol {name!r}; known: {', '.join(sorted(PROTOCOLS))}")
    if not version:
        return LATEST[base]
    key = f"{base}@{version}"
    if key not in PROTOCOLS:
        have = ", ".join(sorted(k for k in PROTOCOLS if k.startswith(base + "@")))
        raise ConfigError(f"protocol {base} has no version {version!r}; known: {have}")
    return PROTOCOLS[key]


def with_label(protocol: str | Protocol, p0: float | None = None, confidence: float | None = None) -> Protocol:
    """``protocol`` with its robust label's ``p0`` and/or ``confidence`` changed (command-line
    ``--p0``/``--confidence``); both must lie in (0, 1), and only a sequential label has them.
    The protocol keeps its name; ``run/protocol_settings`` and ``run/robust_label`` record the values."""
    proto = get_protocol(protocol)
    if p0 is None and confidence is None:
        return proto
    if proto.robust_rule == "k-of-k":
        raise ConfigError(f"protocol {proto.id} labels robust by k of k: --p0 and --confidence need a sequential "
                          f"label (qdg-shake@4 or later)")
    for name, v in (("--p0", p0), ("--confidence", confidence)):
        if v is not None and not (0.0 < float(v) < 1.0):
            raise ConfigError(f"{name} must lie strictly between 0 and 1, got {v}")
    changes = {}
    if p0 is not None:
        changes["robust_p0"] = float(p0)
    if confidence is not None:
        changes["robust_confidence"] = float(confidence)
    out = proto.with_(**changes)
    out.validate()
    return out
