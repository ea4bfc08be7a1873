"""Named, versioned trial protocols: every setting that changes a label lives here.

A protocol is stored with every result (``run/protocol`` holds its name@version and the full
settings as JSON), so that labels can always be traced to the physics that produced them.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace

from qdgset.errors import ConfigError


@dataclass(frozen=True)
class Protocol:
    """Settings of the grasp trial (SI units; times in seconds, angles in radians).

    Timeline of one trial (DESIGN §3), no gravity, hand kinematically driven:

    1. collision query with the hand open (``penetration_tol``): penetration → invalid, no stepping;
    2. ``close_time + settle_time``: a constant closing force ``grasp_force`` per finger, with joint
       damping that bounds the free closing speed to ``close_speed`` (opening-width rate); a blocked
       finger squeezes with the full force; touch/success are read from the contacts afterwards;
    3. shake 1, ``shake_time``: the hand moves ``+shake_distance`` along its approach axis and back,
       then ``-shake_distance`` and back (cosine profile, zero velocity at the ends);
    4. shake 2, ``shake_time``: the same with a rotation of ``±shake_angle`` about the hand's x axis
       through the point ``(0, 0, rotation_pivot_z)`` of the gripper frame;
    the object is held through a shake when both fingers touch it at each of ``shake_checks``
    evenly spaced checks (the last at the end); a trial stops at the first check it fails.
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
    # Domain randomisation (DESIGN §3 item 5).
    dr_trials: int = 10
    dr_position_sigma: float = 0.005
    dr_orientation_sigma: float = 0.0873  # 5° std of the rotation angle, axis uniform
    dr_friction_range: tuple[float, float] = (0.5, 1.2)  # multiplies the object's friction
    dr_mass_range: tuple[float, float] = (0.7, 1.3)  # multiplies the object's mass
    extra: dict = field(default_factory=dict)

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
    def full_steps(self) -> int:
        return self.close_steps + 2 * self.shake_steps

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "Protocol":
        d = json.loads(text)
        for key in ("dr_friction_range", "dr_mass_range"):
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)

    def with_(self, **changes) -> "Protocol":
        """A copy with some settings changed (bump ``version`` or rename when labels change)."""
        return replace(self, **changes)


PROTOCOLS: dict[str, Protocol] = {
    "qdg-shake": Protocol(),
    # The same trial at half the timestep: the reference for checking that labels do not depend on dt.
    "qdg-shake-fine": Protocol(name="qdg-shake-fine", timestep=Protocol().timestep / 2),
    # Twice the default timestep: about twice as fast, but labels move (robust agreement with the
    # default measured at 0.81-0.94 on YCB objects): for quick exploration only.
    "qdg-shake-fast": Protocol(name="qdg-shake-fast", timestep=2 * Protocol().timestep),
}


def get_protocol(name: str | Protocol) -> Protocol:
    """Look a protocol up by name (``qdg-shake``) or ``name@version``; a Protocol passes through."""
    if isinstance(name, Protocol):
        return name
    base, _, version = name.partition("@")
    if base not in PROTOCOLS:
        raise ConfigError(f"unknown protocol {name!r}; known: {', '.join(sorted(PROTOCOLS))}")
    p = PROTOCOLS[base]
    if version and int(version) != p.version:
        raise ConfigError(f"protocol {base} is at version {p.version}, not {version}")
    return p
