"""A parallel-jaw gripper as data: :class:`GripperSpec`, what the engines, the search and the viewer
read about a hand (docs/grippers.md).

Every value is in the grasp frame ``G`` of docs/conventions.md: origin at the hand base, ``+z`` the
approach direction, the fingers closing along ``±x``; metres, kilograms, newtons. Fingers are two
prismatic jaws moved symmetrically by one drive (the Franka hand's rack, the WSG-50's belt): finger
``q = 0`` is closed, ``q = max_finger`` fully open, and both always move by the same amount.

- :func:`panda_spec`: the Franka hand, built from :mod:`qdgset.grippers.panda`'s constants and hulls,
  so every Panda label and file is bit-identical to what the hand-written model gave;
- :func:`qdgset.grippers.load.load_gripper`: a built-in name or a YAML file naming a URDF or MJCF
  model (parsed by MuJoCo's own compiler).
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass, field

import numpy as np

from qdgset.grippers import panda
from qdgset.grippers.panda import HandGeometry


@dataclass(frozen=True, eq=False)
class GripperSpec:
    """One parallel-jaw gripper (frame ``G``, SI units).

    Geometry: ``geometry`` holds one convex hull for the hand body (in ``G``) and one per finger in
    the finger's own body frame (origin at ``(0, 0, finger_joint_z)``, finger closed, ``q = 0``); the
    left finger opens towards ``+x``. ``closed_gap`` is the distance between the pads when shut (0 for
    jaws that meet), so the opening at finger position ``q`` is ``closed_gap + 2q``.

    Heights along ``+z``: ``palm_z`` the top of the hand body between the fingers, ``pad_z_min`` ..
    ``pad_z_max`` the flat inner faces of the fingers, ``tcp_z`` the pad centre (the point a grasp
    is centred on), ``fingertip_z`` the finger ends.

    Drive: each finger presses with ``grasp_force`` (N) and the opening closes at ``close_speed``
    (m/s). For the Franka hand (``force_from_protocol``) both come from the trial protocol (70 N and
    0.1 m/s in every registered protocol, as in the paper) so that protocol experiments keep working;
    every other gripper brings its own.
    """

    name: str
    acronym_type: str
    geometry: HandGeometry
    finger_joint_z: float
    max_finger: float
    closed_gap: float
    palm_z: float
    pad_z_min: float
    pad_z_max: float
    tcp_z: float
    fingertip_z: float
    hand_mass: float
    finger_mass: float
    grasp_force: float
    close_speed: float
    force_from_protocol: bool = False
    description: str = ""
    source: str = ""
    sources: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ derived
    @property
    def max_opening(self) -> float:
        """Distance between the pads fully open (m)."""
        return self.closed_gap + 2 * self.max_finger

    @property
    def finger_depth(self) -> float:
        """How far the fingers reach beyond the palm (m): the deepest an object can sit in the hand."""
        return self.fingertip_z - self.palm_z

    def force(self, protocol) -> float:
        """Squeeze per finger (N) under ``protocol``."""
        return float(protocol.grasp_force) if self.force_from_protocol else float(self.grasp_force)

    def speed(self, protocol) -> float:
        """Closing speed of the opening (m/s) under ``protocol``."""
        return float(protocol.close_speed) if self.force_from_protocol else float(self.close_speed)

    def finger_points(self, width: float) -> np.ndarray:
        """Pad centres of both fingers in ``G`` for an opening ``width`` (m): rows left, right."""
        half = 0.5 * float(width)
        return np.array([[half, 0.0, self.tcp_z], [-half, 0.0, self.tcp_z]])

    def grasp_pose(self, tcp: np.ndarray, approach: np.ndarray, closing: np.ndarray) -> np.ndarray:
        """``T_object_gripper`` whose pad centre sits at ``tcp`` (object frame, m); see
        :func:`qdgset.grippers.panda.grasp_pose`."""
        return panda.grasp_pose(tcp, approach, closing, tcp_z=self.tcp_z)

    def summary(self) -> dict:
        """The numbers a user checks a spec by (JSON-able, metres and kilograms)."""
        g = self.geometry
        return {
            "name": self.name,
            "type": self.acronym_type,
            "max_opening_m": round(self.max_opening, 6),
            "finger_travel_m": round(self.max_finger, 6),
            "closed_gap_m": round(self.closed_gap, 6),
            "palm_z_m": round(self.palm_z, 6),
            "pad_z_m": [round(self.pad_z_min, 6), round(self.pad_z_max, 6)],
            "tcp_z_m": round(self.tcp_z, 6),
            "fingertip_z_m": round(self.fingertip_z, 6),
            "finger_depth_m": round(self.finger_depth, 6),
            "hand_extent_m": np.round(g.hand.max(0) - g.hand.min(0), 6).tolist(),
            "pad_size_m": np.round(_pad_size(g.finger_left), 6).tolist(),
            "hand_mass_kg": self.hand_mass,
            "finger_mass_kg": self.finger_mass,
            "grasp_force_n": self.grasp_force,
            "close_speed_m_s": self.close_speed,
            "force_from_protocol": self.force_from_protocol,
            "description": self.description,
            "source": self.source,
            "sources": dict(self.sources),
        }

    def to_json(self) -> str:
        """Everything in the spec, hull vertices included, as JSON (recorded in grasp files' ``run/``)."""
        g = self.geometry
        doc = self.summary()
        doc["finger_joint_z_m"] = self.finger_joint_z
        doc["hulls"] = {k: np.asarray(getattr(g, k)).tolist() for k in ("hand", "finger_left", "finger_right")}
        return json.dumps(doc, sort_keys=True)

    @functools.cached_property
    def digest(self) -> str:
        """sha256 of :meth:`to_json`, 16 hex digits (a cache and catalog key)."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()[:16]

    def __repr__(self) -> str:
        return f"GripperSpec({self.name!r}, opening {self.max_opening * 1000:.1f} mm, tcp z {self.tcp_z * 1000:.1f} mm)"


def _pad_size(finger: np.ndarray) -> np.ndarray:
    """(y, z) extent of a left finger's inner face: the hull vertices within 1 mm of its innermost x."""
    inner = finger[finger[:, 0] <= finger[:, 0].min() + 1e-3]
    return inner[:, 1:].max(0) - inner[:, 1:].min(0)


@functools.lru_cache(maxsize=1)
def panda_spec() -> GripperSpec:
    """The Franka Emika Panda hand in ACRONYM's frame (the default gripper, :mod:`qdgset.grippers.panda`)."""
    return GripperSpec(
        name="panda",
        acronym_type="panda",
        geometry=panda.hand_geometry(),
        finger_joint_z=panda.FINGER_JOINT_Z,
        max_finger=panda.MAX_FINGER,
        closed_gap=0.0,
        palm_z=panda.PALM_Z,
        pad_z_min=panda.PAD_Z_MIN,
        pad_z_max=panda.PAD_Z_MAX,
        tcp_z=panda.TCP_Z,
        fingertip_z=panda.FINGERTIP_Z,
        hand_mass=panda.HAND_MASS,
        finger_mass=panda.FINGER_MASS,
        grasp_force=panda.GRASP_FORCE_N,
        close_speed=0.1,
        force_from_protocol=True,
        description="Franka Emika Panda hand (Franka Hand), ACRONYM's gripper",
        source="pybullet_data/franka_panda/meshes/collision (hand.obj, finger.obj)",
        sources={
            "grasp force": "70 N continuous, 140 N peak (Franka Emika, Franka Hand data sheet)",
            "stroke": "80 mm, 40 mm per finger (Franka Emika, Franka Hand data sheet)",
            "speed": "0.05 m/s per finger (Franka Emika, libfranka gripper documentation)",
            "mass": "0.73 kg hand, 0.015 kg per finger (Franka Emika URDF inertials)",
        },
    )


def spec_from_json(text: str) -> GripperSpec:
    """The :class:`GripperSpec` :meth:`GripperSpec.to_json` wrote (as recorded in a grasp file's ``run/``)."""
    from scipy.spatial import ConvexHull

    d = json.loads(text)
    hulls = {k: np.asarray(v, float) for k, v in d["hulls"].items()}
    faces = {k: np.asarray(ConvexHull(v).simplices) for k, v in hulls.items()}
    geo = HandGeometry(hulls["hand"], hulls["finger_left"], hulls["finger_right"],
                       faces["hand"], faces["finger_left"], faces["finger_right"])
    return GripperSpec(
        name=d["name"], acronym_type=d["type"], geometry=geo, finger_joint_z=float(d["finger_joint_z_m"]),
        max_finger=float(d["finger_travel_m"]), closed_gap=float(d["closed_gap_m"]), palm_z=float(d["palm_z_m"]),
        pad_z_min=float(d["pad_z_m"][0]), pad_z_max=float(d["pad_z_m"][1]), tcp_z=float(d["tcp_z_m"]),
        fingertip_z=float(d["fingertip_z_m"]), hand_mass=float(d["hand_mass_kg"]), finger_mass=float(d["finger_mass_kg"]),
        grasp_force=float(d["grasp_force_n"]), close_speed=float(d["close_speed_m_s"]),
        force_from_protocol=bool(d["force_from_protocol"]), description=d.get("description", ""),
        source=d.get("source", ""), sources=d.get("sources", {}),
    )
