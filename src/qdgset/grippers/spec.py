"""A parallel-jaw gripper as data: :class:`GripperSpec`, what the engines, the search and the viewer
read about a hand (docs/grippers.md).

Every value is in the grasp frame ``G`` of docs/conventions.md: origin at the hand base, ``+z`` the
approach direction, the fingers closing along ``±x``; metres, kilograms, newtons. The two fingers
are moved symmetrically by one drive; finger ``q = 0`` is shut, ``q = max_finger`` fully open, and
both always move by the same amount. Two kinds (``kinematics``):

- ``prismatic``: jaws sliding along ``±x`` (the Franka hand's rack, the WSG-50's belt); ``q`` in m;
- ``parallel-linkage``: each finger rides on a crank of length ``crank`` turning about an axis along
  ``y`` through ``(±pivot_x, 0, pivot_z)`` and keeps its orientation (a four-bar parallelogram, as
  in the xArm and Robotiq grippers), so its pad moves on an arc; ``q`` is the crank angle (rad) from
  shut, ``crank_angle`` the left crank's angle from ``+z`` towards ``+x`` when shut.

- :func:`panda_spec`: the Franka hand, built from :mod:`qdgset.grippers.panda`'s constants and hulls,
  so every Panda label and file is bit-identical to what the hand-written model gave;
- :func:`qdgset.grippers.load.load_gripper`: a built-in name or a YAML file naming a URDF or MJCF
  model (parsed by MuJoCo's own compiler).
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass, field, fields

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

    ``notes``: what the reading of the model changed or the model leaves out (a mimic joint's
    range, the spec's ``limits``, an underactuated finger's adaptive mode), printed by
    ``qdgset gripper check``; recorded only where there are some.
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
    kinematics: str = "prismatic"
    crank: float = 0.0
    pivot_x: float = 0.0
    pivot_z: float = 0.0
    crank_angle: float = 0.0
    knuckle_left: np.ndarray | None = None
    knuckle_right: np.ndarray | None = None
    knuckle_mass: float = 0.0
    description: str = ""
    source: str = ""
    sources: dict = field(default_factory=dict)
    notes: tuple = ()

    # ------------------------------------------------------------------ derived
    @property
    def linkage(self) -> bool:
        """True for a parallel-linkage gripper (fingers on cranks), False for prismatic jaws."""
        return self.kinematics == "parallel-linkage"

    @property
    def hand_genes(self) -> tuple[str, ...]:
        """Genes a search adds for the hand's configuration: none (a hand's are its synergy, spread)."""
        return ()

    @property
    def max_opening(self) -> float:
        """Distance between the pads fully open (m)."""
        if not self.linkage:
            return self.closed_gap + 2 * self.max_finger
        return self.opening_at(self.max_finger)

    def finger_offset(self, q: float) -> np.ndarray:
        """Translation (m, ``G``) of the left finger from its shut pose at finger position ``q``
        (the right finger's is the same with ``x`` negated)."""
        if not self.linkage:
            return np.array([float(q), 0.0, 0.0])
        a0 = self.crank_angle
        return self.crank * np.array([np.sin(a0 + q) - np.sin(a0), 0.0, np.cos(a0 + q) - np.cos(a0)])

    def opening_at(self, q: float) -> float:
        """Distance between the pads at finger position ``q`` (m)."""
        return self.closed_gap + 2.0 * float(self.finger_offset(q)[0])

    def q_for_opening(self, width: float) -> float:
        """The finger position whose opening is ``width`` (m), clipped to the range."""
        if not self.linkage:
            return float(np.clip(0.5 * (width - self.closed_gap), 0.0, self.max_finger))
        lo, hi = 0.0, self.max_finger
        for _ in range(60):  # the opening grows monotonically with q
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self.opening_at(mid) < width else (lo, mid)
        return 0.5 * (lo + hi)

    def fingers_at(self, q: float) -> tuple[np.ndarray, np.ndarray]:
        """Both finger hulls in ``G`` at finger position ``q`` (rows left, right)."""
        g = self.geometry
        z = np.array([0.0, 0.0, self.finger_joint_z])
        off = self.finger_offset(q)
        return g.finger_left + z + off, g.finger_right + z + off * [-1.0, 1.0, 1.0]

    def linkage_sides(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]]:
        """Per side (left, right) of a linkage: the crank's pivot and its vector to the finger body's
        origin when shut (m, ``G``), the finger hull in that body's frame, and the knuckle hull
        (knuckle frame: origin at the pivot, axes of ``G`` when shut; None when the model has none)."""
        jz = np.array([0.0, 0.0, self.finger_joint_z])
        out = []
        for sx, finger, knuckle in ((1.0, self.geometry.finger_left, self.knuckle_left),
                                    (-1.0, self.geometry.finger_right, self.knuckle_right)):
            pivot = np.array([sx * self.pivot_x, 0.0, self.pivot_z])
            c0 = self.crank * np.array([sx * np.sin(self.crank_angle), 0.0, np.cos(self.crank_angle)])
            out.append((pivot, c0, finger + jz - pivot - c0, knuckle))
        return out

    @functools.cached_property
    def knuckle_reach(self) -> float:
        """The farthest a knuckle point lies from its pivot (m; 0 without knuckles)."""
        ks = [k for k in (self.knuckle_left, self.knuckle_right) if k is not None]
        return max((float(np.linalg.norm(k, axis=1).max()) for k in ks), default=0.0)

    def crank_step(self, finger_dist: float | None, knuckle_dist: float | None, gap: float) -> float | None:
        """Conservative advancement of a linkage: the crank turn (rad) that brings the nearest pad or
        knuckle point to ``gap`` (m) from the object, given their distances (None: nothing near);
        a turn of dq moves a pad point by at most ``crank``·dq and a knuckle point by at most
        ``knuckle_reach``·dq. None where nothing is near or the pads are already within ``2·gap``."""
        if finger_dist is None and knuckle_dist is None:
            return None
        dq = np.inf
        if finger_dist is not None:
            dq = (finger_dist - gap) / self.crank
        if knuckle_dist is not None:
            dq = min(dq, (knuckle_dist - gap) / self.knuckle_reach)
        return None if dq * self.crank <= gap else float(dq)

    def advance(self, nearest, gap: float, iterations: int = 12) -> float:
        """Conservative advancement of the open fingers, for an engine to skip their free travel:
        the finger position (m, or rad for a linkage) from which they reach ``gap`` (m) from the
        object, starting fully open. ``nearest(q)`` puts the fingers at ``q`` and returns the
        nearest pad and knuckle distances to the object (m; None where nothing is in range).

        A prismatic finger moves along its own axis, so moving both by the nearest pad distance
        less the gap cannot make them touch; a linkage turns by :meth:`crank_step`. It repeats
        until the pads are within ``2·gap``, nothing is near, or the fingers are shut."""
        q = self.max_finger
        for _ in range(iterations):
            finger, knuckle = nearest(q)
            if self.linkage:
                dq = self.crank_step(finger, knuckle, gap)
                if dq is None:
                    break
                q = max(0.0, q - dq)
            else:
                if finger is None or finger <= 2.0 * gap:
                    break
                q = max(0.0, q - (finger - gap))
            if q == 0.0:
                break
        return q

    def knuckles_at(self, q: float) -> list[np.ndarray]:
        """The crank (knuckle) hulls in ``G`` at finger position ``q`` (empty for prismatic jaws)."""
        if not self.linkage or self.knuckle_left is None:
            return []
        c, s = np.cos(q), np.sin(q)
        Ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # left crank: +z turns towards +x
        Rm = Ry.T  # the right one turns the other way
        pl, pr = np.array([self.pivot_x, 0.0, self.pivot_z]), np.array([-self.pivot_x, 0.0, self.pivot_z])
        return [self.knuckle_left @ Ry.T + pl, self.knuckle_right @ Rm.T + pr]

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
            "pad_size_m": np.round(_pad_size(pad_vertices(g.finger_left)), 6).tolist(),
            "hand_mass_kg": self.hand_mass,
            "finger_mass_kg": self.finger_mass,
            "grasp_force_n": self.grasp_force,
            "close_speed_m_s": self.close_speed,
            "force_from_protocol": self.force_from_protocol,
            "kinematics": self.kinematics,
            "description": self.description,
            "source": self.source,
            "sources": dict(self.sources),
            **({"notes": list(self.notes)} if self.notes else {}),
        }

    def to_json(self) -> str:
        """Everything in the spec, hull vertices included, as JSON (recorded in grasp files' ``run/``)."""
        g = self.geometry
        doc = self.summary()
        doc["finger_joint_z_m"] = self.finger_joint_z
        doc["exact"] = {f.name: getattr(self, f.name) for f in fields(self)
                        if isinstance(getattr(self, f.name), (int, float, str, bool))}
        doc["hulls"] = {k: np.asarray(getattr(g, k)).tolist() for k in ("hand", "finger_left", "finger_right")}
        if self.linkage:
            doc["linkage"] = {"crank_m": self.crank, "pivot_x_m": self.pivot_x, "pivot_z_m": self.pivot_z,
                              "crank_angle_rad": self.crank_angle, "range_rad": self.max_finger,
                              "knuckle_mass_kg": self.knuckle_mass}
            if self.knuckle_left is not None:
                doc["hulls"]["knuckle_left"] = np.asarray(self.knuckle_left).tolist()
                doc["hulls"]["knuckle_right"] = np.asarray(self.knuckle_right).tolist()
        return json.dumps(doc, sort_keys=True)

    @functools.cached_property
    def digest(self) -> str:
        """sha256 of :meth:`to_json`, 16 hex digits (a cache and catalog key)."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()[:16]

    def __repr__(self) -> str:
        return f"GripperSpec({self.name!r}, opening {self.max_opening * 1000:.1f} mm, tcp z {self.tcp_z * 1000:.1f} mm)"


def pad_vertices(finger: np.ndarray) -> np.ndarray:
    """A left finger's inner face (its pad): the hull vertices within 1 mm of its innermost x."""
    return finger[finger[:, 0] <= finger[:, 0].min() + 1e-3]


def _pad_size(pad: np.ndarray) -> np.ndarray:
    """(y, z) extent of a pad's vertices."""
    return pad[:, 1:].max(0) - pad[:, 1:].min(0)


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
    faces = {k: np.asarray(ConvexHull(hulls[k]).simplices) for k in ("hand", "finger_left", "finger_right")}
    geo = HandGeometry(hulls["hand"], hulls["finger_left"], hulls["finger_right"],
                       faces["hand"], faces["finger_left"], faces["finger_right"])
    return GripperSpec(geometry=geo, knuckle_left=hulls.get("knuckle_left"), knuckle_right=hulls.get("knuckle_right"),
                       sources=d.get("sources", {}), notes=tuple(d.get("notes", ())), **d["exact"])
