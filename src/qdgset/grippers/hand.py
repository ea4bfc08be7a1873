"""Multi-finger hands as data: a publisher's MJCF, URDF or xacro model plus a small YAML
(docs/grippers.md, "Hands").

The YAML names the palm body, the grasp frame relative to the palm, the fingers, the actuated
joints, each joint's torque limit and its source, the pre-shape (open joint values) and named
synergies (joints with open and closed targets); :func:`load_hand` reads it and the model into a
:class:`HandSpec`. What the loader does to the model (each step printed by ``qdgset gripper check``):

- only the palm body and what it carries are kept, with the palm at the origin of the hand model
  (an MJCF palm below a forearm or wrist becomes the root; the palm's own joints go);
  actuators, tendons, sensors, keyframes and the model's own options are dropped (the trial adds
  its own), each tendon an actuator drove named in a note; the YAML's ``mimic`` couples joints
  (Shadow's J1 following J2) as joint equalities;
- meshes are read once (trimesh) and stored in the model, so the hand needs no files afterwards;
  a missing mesh used only by visual geoms (``contype = conaffinity = 0``) is skipped with a note,
  a missing collision mesh is an error; the YAML's ``meshes`` maps a mesh file to another (a
  COLLADA ``.dae`` to the package's STL twin: MuJoCo cannot read DAE);
- every body's mass and inertia are read from the model compiled *with* its visual geometry
  (visual meshes carry the Allegro's mass) and set explicitly; then the visual geoms are dropped;
- a body named in ``masses`` gets that mass (kg) and the inertia of its collision geometry's convex
  hull at uniform density; a moving body left without mass gets it from its collision hull at
  ``density`` (kg/m³); both are stated in :attr:`HandSpec.notes`.

Frames: ``G`` is the hand's grasp frame (origin on the palm face, ``+z`` the approach direction,
``+x`` the axis the rotation shake turns about); joint values are radians (or metres for slides).
Nothing here imports a layer above :mod:`qdgset.objects`.
"""

from __future__ import annotations

import fnmatch
import functools
import io
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from qdgset.errors import ConfigError
from qdgset.grippers.load import _grasp_frame, _mimics, _urdf_with_assets, canonical_gripper, load_gripper
from qdgset.grippers.ros import compile_xacro, is_xacro, package_folders, package_root, resolve_package_url

_REQUIRED = ("name", "model", "palm", "frame", "effort")
_KNOWN = set(_REQUIRED) | {"type", "description", "packages", "args", "meshes", "joints", "fingers", "thumb",
                           "preshape", "closed", "synergies", "masses", "density", "sources", "notes", "limits",
                           "spread", "mimic"}


class HandError(ConfigError):
    """A hand YAML or model that cannot be used (one line; the CLI exits with status 2)."""


@dataclass(frozen=True)
class Finger:
    """One finger: its name, the body at its root (a child of the palm) and the bodies it moves."""

    name: str
    root: str
    bodies: tuple[str, ...]
    joints: tuple[str, ...]  # the actuated joints that move it


@dataclass(frozen=True)
class Synergy:
    """A named closing motion: ``joints`` go from ``open`` to ``closed`` (rad); other joints stay at the pre-shape."""

    name: str
    joints: tuple[str, ...]
    open: tuple[float, ...]
    closed: tuple[float, ...]
    fingers: tuple[str, ...]
    derived: bool = False


@dataclass(frozen=True, eq=False)
class HandSpec:
    """A hand as data: its cleaned MuJoCo model (palm at the origin, collision geometry only,
    explicit inertials, mimic joints as joint equalities) and what the YAML says about it."""

    name: str
    type: str
    description: str
    path: Path  # the YAML file
    model_path: Path
    palm: str
    T_palm_G: np.ndarray  # the grasp frame in the palm body's frame (4,4; m)
    joints: tuple[str, ...]  # actuated joints, in the order of every joint vector
    ranges: np.ndarray  # (n,2) rad
    effort: np.ndarray  # (n,) N·m (N for slides): the actuator's force limit
    effort_source: tuple[str, ...]
    preshape: np.ndarray  # (n,) open joint values
    fingers: tuple[Finger, ...]
    thumb: str | None
    opposition: tuple[tuple[str, str], ...]  # finger pairs that can hold from opposite sides
    synergies: tuple[Synergy, ...]
    mass: float  # kg, the whole hand as the trial simulates it
    #: an actuated joint the search sets per grasp within its range (Barrett's finger spread) and
    #: holds while closing; None: every grasp opens at the pre-shape
    spread: str | None = None
    sources: dict = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    _xml: str = field(default="", repr=False)  # the cleaned hand, MJCF; meshes inline

    @property
    def T_G_palm(self) -> np.ndarray:
        return np.linalg.inv(self.T_palm_G)

    def mjspec(self):
        """A fresh :class:`mujoco.MjSpec` of the cleaned hand (palm body at the origin)."""
        import mujoco

        return mujoco.MjSpec.from_string(self._xml)

    @functools.cached_property
    def model(self):
        """The cleaned hand compiled alone (for kinematic queries; the trial compiles its own scene)."""
        return self.mjspec().compile()

    def synergy(self, which: int | str) -> Synergy:
        if isinstance(which, str):
            for s in self.synergies:
                if s.name == which:
                    return s
            raise ConfigError(f"hand {self.name}: no synergy {which!r} (synergies: {', '.join(s.name for s in self.synergies)})")
        if not 0 <= int(which) < len(self.synergies):
            raise ConfigError(f"hand {self.name}: synergy index {which} out of range 0..{len(self.synergies) - 1}")
        return self.synergies[int(which)]

    def targets(self, which: int | str, t: float = 1.0) -> np.ndarray:
        """Actuated joint values (n,) of synergy ``which`` a fraction ``t`` of the way from open to closed."""
        s = self.synergy(which)
        q = self.preshape.copy()
        for j, a, b in zip(s.joints, s.open, s.closed):
            q[self.joints.index(j)] = a + t * (b - a)
        return q

    def qpos(self, q: np.ndarray) -> np.ndarray:
        """The hand model's full qpos for actuated joint values ``q`` (mimic joints follow)."""
        return full_qpos(self.model, self.joints, q)

    def geom_points(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Collision geometry points in the grasp frame ``G`` (m) per finger name (and ``palm``) at ``q``."""
        import mujoco

        m = self.model
        d = mujoco.MjData(m)
        d.qpos[:] = self.qpos(q)
        mujoco.mj_kinematics(m, d)
        T = self.T_G_palm
        owner = _body_owner(m, self.fingers)
        out: dict[str, list[np.ndarray]] = {}
        for g in range(m.ngeom):
            pts = _geom_points(m, d, [g])
            out.setdefault(owner.get(int(m.geom_bodyid[g]), "palm"), []).append(pts @ T[:3, :3].T + T[:3, 3])
        return {k: np.concatenate(v) for k, v in out.items()}

    @functools.cached_property
    def links(self) -> tuple[tuple[str, str, np.ndarray], ...]:
        """The bodies that carry collision geometry, in body order: (finger name or ``palm``, body
        name, the points of its geoms (as :meth:`geom_points` takes them) in the body's own frame, m).
        Each moves rigidly: :meth:`link_poses` places them at any joint values."""
        import mujoco

        m = self.model
        d = mujoco.MjData(m)
        d.qpos[:] = self.qpos(self.preshape)
        mujoco.mj_kinematics(m, d)
        owner = _body_owner(m, self.fingers)
        out = []
        for b in range(m.nbody):
            geoms = [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) == b]
            pts = _geom_points(m, d, geoms) if geoms else np.zeros((0, 3))
            if len(pts):
                R = d.xmat[b].reshape(3, 3)
                out.append((owner.get(b, "palm"), m.body(b).name, (pts - d.xpos[b]) @ R))
        return tuple(out)

    def link_poses(self, q: np.ndarray) -> np.ndarray:
        """``T_G_body`` (L,4,4) of each of :attr:`links` at actuated joint values ``q``."""
        import mujoco

        m = self.model
        d = mujoco.MjData(m)
        d.qpos[:] = self.qpos(q)
        mujoco.mj_kinematics(m, d)
        ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name) for _o, name, _p in self.links]
        T = np.tile(np.eye(4), (len(ids), 1, 1))
        T[:, :3, :3] = d.xmat[ids].reshape(-1, 3, 3)
        T[:, :3, 3] = d.xpos[ids]
        return self.T_G_palm @ T

    @functools.cached_property
    def _finger_geoms(self) -> dict[str, tuple[int, list[int]]]:
        """Per finger: its root body's id and its geoms' ids (in :attr:`model`)."""
        import mujoco

        m = self.model
        owner = _body_owner(m, self.fingers)
        return {f.name: (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f.root),
                         [g for g in range(m.ngeom) if owner.get(int(m.geom_bodyid[g])) == f.name]) for f in self.fingers}

    def fingertips(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Per finger, its collision point farthest from the finger's root, in ``G`` (m)."""
        import mujoco

        m = self.model
        d = mujoco.MjData(m)
        d.qpos[:] = self.qpos(q)
        mujoco.mj_kinematics(m, d)
        T = self.T_G_palm
        out = {}
        for name, (b, geoms) in self._finger_geoms.items():
            p = _geom_points(m, d, geoms)
            out[name] = T[:3, :3] @ p[np.argmax(np.linalg.norm(p - d.xpos[b], axis=1))] + T[:3, 3]
        return out

    #: how far (m) ahead of the palm face both fingertips of a pair must stand for their gap to count
    #: in :attr:`span`: where the antipodal space's contacts start (1 cm above the palm)
    SPAN_MIN_Z = 0.010

    @functools.cached_property
    def span(self) -> float:
        """The widest object (m) the hand can close on, an upper bound: the widest gap across the
        approach axis between the fingertips of an opposing pair while both stand at least
        :attr:`SPAN_MIN_Z` ahead of the palm face, at the pre-shape or along a synergy that closes
        both, until the tips meet (:meth:`span_pairs`)."""
        return max(w for _, _, _, _, w in self.span_pairs())

    def span_pairs(self, steps: int = 40) -> list[tuple[str, str, str, float, float]]:
        """(synergy, finger a, finger b, t, gap) per opposing pair that a synergy closes (both
        fingers in it; the pre-shape alone where no synergy closes a pair): the widest gap (m) across
        the approach axis (in G's x-y plane) between the two fingertips at a fraction ``t`` of the
        closing (0: the pre-shape) where both tips stand at least :attr:`SPAN_MIN_Z` ahead of the
        palm face, counted until the gap is smallest (the tips have met: fingers that cross
        hold nothing wider); 0 where they never do. The along-approach offset between the tips
        is left out (an Allegro thumb upright, 125 mm ahead, and an index flat on the palm are not
        297 mm apart across any object), and so is a fingertip level with or behind the palm face
        (a flat hand's fingers at its pre-shape): it touches no side of an object held ahead of it."""
        out = []
        cases = [(s.name, a, b) for s in self.synergies for a, b in self.opposition
                 if a in s.fingers and b in s.fingers]
        ts = np.linspace(0.0, 1.0, steps + 1)
        if not cases:
            cases, ts = [(None, a, b) for a, b in self.opposition], np.zeros(1)
        for name, a, b in cases:
            gap, ahead = [], []
            for t in ts:
                tips = self._tips_along(name, float(t))
                A, B = tips[a], tips[b]
                gap.append(float(np.linalg.norm((A - B)[:2])))
                ahead.append(min(A[2], B[2]) >= self.SPAN_MIN_Z)
            upto = int(np.argmin(gap)) + 1
            k = max(range(upto), key=lambda i: gap[i] if ahead[i] else -1.0)
            out.append((name or "pre-shape", a, b, float(ts[k]), gap[k] if ahead[k] else 0.0))
        return out

    def _tips_along(self, synergy: str | None, t: float) -> dict[str, np.ndarray]:
        """:meth:`fingertips` a fraction ``t`` along ``synergy`` (None: the pre-shape), memoised."""
        memo = self.__dict__.setdefault("_tips_memo", {})
        if (synergy, t) not in memo:
            memo[(synergy, t)] = self.fingertips(self.preshape if synergy is None else self.targets(synergy, t))
        return memo[(synergy, t)]

    def closing_gaps(self, synergy: str, steps: int = 40) -> list[tuple[str, str, float, float, float, float]]:
        """Per opposing pair the synergy moves (both fingers in it): (a, b, gap open, nearest gap, t
        of the nearest, gap closed), fingertip to fingertip (m). A nearest gap well below the closed
        one says the tips pass each other before the synergy ends (they cross: an object between them
        is swept away, not pinched)."""
        s = self.synergy(synergy)
        ts = np.linspace(0.0, 1.0, steps + 1)
        out = []
        for a, b in self.opposition:
            if a in s.fingers and b in s.fingers:
                g = [float(np.linalg.norm(self._tips_along(s.name, float(t))[a] - self._tips_along(s.name, float(t))[b])) for t in ts]
                k = int(np.argmin(g))
                out.append((a, b, g[0], g[k], float(ts[k]), g[-1]))
        return out

    @functools.cached_property
    def reach(self) -> float:
        """How far (m) the hand reaches ahead of the grasp frame's origin along approach (+z), at the
        pre-shape or along any synergy (the farthest collision point)."""
        zs = [max(p[:, 2].max() for p in self.geom_points(self.preshape).values())]
        for s in self.synergies:
            for t in (0.5, 1.0):
                zs.append(max(p[:, 2].max() for p in self.geom_points(self.targets(s.name, t)).values()))
        return float(max(zs))

    # ---- what the search and the files read of any gripper (docs/grippers.md, "What the search reads")
    @property
    def palm_z(self) -> float:
        """Height (m, ``G`` z) of the palm face: 0, the grasp frame's origin lies on it."""
        return 0.0

    @property
    def fingertip_z(self) -> float:
        """How far the hand reaches along approach (m): :attr:`reach`; the archive's reach and the
        far end of the spaces' standoff range."""
        return self.reach

    @property
    def tcp_z(self) -> float:
        """The depth (m, ``G`` z) a grasp is centred on: half the reach."""
        return 0.5 * self.reach

    @property
    def max_opening(self) -> float:
        """The widest object the open hand takes (m): :attr:`span`."""
        return self.span

    @property
    def acronym_type(self) -> str:
        """``gripper/type`` of a grasp file: the hand's type (its name unless the YAML says otherwise)."""
        return self.type

    @property
    def hand_genes(self) -> tuple[str, ...]:
        """The genes a search adds to its pose genes: the synergy, and the spread joint's value
        where the hand has one (a parallel-jaw :class:`~qdgset.grippers.spec.GripperSpec` has none)."""
        return ("synergy",) + (("spread",) if self.spread else ())

    def to_json(self) -> str:
        """The hand as JSON (``run/gripper_json``): the YAML's file and everything the loader read."""
        import json

        return json.dumps({**self.summary(), "path": str(self.path), "model_path": str(self.model_path),
                           "spread": self.spread, "T_palm_G": np.asarray(self.T_palm_G).tolist()}, sort_keys=True)

    @property
    def digest(self) -> str:
        """A short hash of :meth:`to_json` without the file paths (the same hand read from another folder matches)."""
        import hashlib
        import json

        d = json.loads(self.to_json())
        for k in ("path", "model_path", "notes", "sources"):
            d.pop(k, None)
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    def summary(self) -> dict:
        """What ``qdgset gripper check`` prints, as plain data."""
        return {
            "name": self.name, "type": self.type, "description": self.description, "kind": "hand",
            "palm": self.palm, "mass_kg": self.mass, "span_m": self.span, "reach_m": self.reach,
            "thumb": self.thumb, "opposition": [list(p) for p in self.opposition],
            "fingers": {f.name: list(f.joints) for f in self.fingers},
            "joints": [{"name": j, "range": self.ranges[i].tolist(), "preshape": float(self.preshape[i]),
                        "effort": float(self.effort[i]), "effort_source": self.effort_source[i]}
                       for i, j in enumerate(self.joints)],
            "synergies": [{"name": s.name, "fingers": list(s.fingers), "derived": s.derived,
                           "joints": {j: [a, b] for j, a, b in zip(s.joints, s.open, s.closed)}} for s in self.synergies],
            "sources": dict(self.sources), "notes": list(self.notes),
        }


# --------------------------------------------------------------------------- helpers on models
def mimics(model) -> dict[int, tuple[int, float, float]]:
    """Mimic joints: joint id → (the joint it follows, offset, multiplier), from joint equalities."""

    return _mimics(model)


def full_qpos(model, joints: tuple[str, ...], q: np.ndarray, qpos0: np.ndarray | None = None) -> np.ndarray:
    """qpos of ``model`` with the named joints at ``q`` and every mimic joint following its leader."""
    import mujoco

    out = (model.qpos0 if qpos0 is None else qpos0).copy()
    for name, v in zip(joints, np.asarray(q, float)):
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        out[model.jnt_qposadr[j]] = v
    mm = mimics(model)
    for _ in range(4):  # chains of mimics
        for j, (lead, c0, c1) in mm.items():
            a, b = model.jnt_qposadr[j], model.jnt_qposadr[lead]
            out[a] = model.qpos0[a] + c0 + c1 * (out[b] - model.qpos0[b])
    return out


def _geom_points(model, data, geoms: list[int]) -> np.ndarray:
    """Points (world frame, m) covering the geoms: mesh vertices, box corners, rings on round primitives."""
    import mujoco

    G = mujoco.mjtGeom
    pts = []
    u = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    ring = np.stack([np.cos(u), np.sin(u), np.zeros_like(u)], 1)
    for g in geoms:
        typ, s = int(model.geom_type[g]), model.geom_size[g]  # int: numpy ints are never `in` a tuple of enums
        if typ == int(G.mjGEOM_MESH):
            mid = model.geom_dataid[g]
            a, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
            local = model.mesh_vert[a:a + n].astype(float)
        elif typ == int(G.mjGEOM_BOX):
            local = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float) * s
        elif typ in (int(G.mjGEOM_SPHERE), int(G.mjGEOM_ELLIPSOID)):
            r = s[:3] if typ == int(G.mjGEOM_ELLIPSOID) else np.full(3, s[0])
            local = np.concatenate([ring, ring[:, [0, 2, 1]], ring[:, [2, 0, 1]]]) * r
        elif typ in (int(G.mjGEOM_CAPSULE), int(G.mjGEOM_CYLINDER)):
            h = s[1] + (s[0] if typ == int(G.mjGEOM_CAPSULE) else 0.0)
            local = np.concatenate([ring * s[0] + [0, 0, h], ring * s[0] - [0, 0, h], ring * s[0] + [0, 0, s[1]],
                                    ring * s[0] - [0, 0, s[1]]])
        else:
            continue
        pts.append(local @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g])
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def _descendants(model, body: int) -> list[int]:
    out = [body]
    for b in range(body + 1, model.nbody):
        if int(model.body_parentid[b]) in out:
            out.append(b)
    return out


def _body_owner(model, fingers: tuple[Finger, ...]) -> dict[int, str]:
    import mujoco

    own = {}
    for f in fingers:
        for name in f.bodies:
            own[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)] = f.name
    return own


# --------------------------------------------------------------------------- reading the model
def _read_mesh(path: Path):
    import trimesh

    try:
        m = trimesh.load(str(path), force="mesh", process=True)
    except Exception as exc:  # trimesh raises many kinds for unreadable files
        raise HandError(f"{path}: cannot read this mesh ({type(exc).__name__}: {exc})") from None
    if len(m.vertices) < 4 or len(m.faces) < 1:
        raise HandError(f"{path}: an empty mesh")
    return m


def _mesh_map(doc: dict, p: Path) -> dict[str, Path]:
    v = doc.get("meshes") or {}
    if not isinstance(v, dict) or not all(isinstance(k, str) and isinstance(x, str) for k, x in v.items()):
        raise HandError(f"{p}: field 'meshes' must map mesh file names to replacement files (relative to the model's package or this file)")
    return dict(v)


def _urdf_source(path: Path, doc: dict, p: Path, packages: dict[str, Path]):
    """The MjSpec of a URDF/xacro hand, the palm link as its root, DAE meshes mapped by ``meshes``."""
    import mujoco


    if is_xacro(path):
        text = compile_xacro(path, doc.get("args"), packages, p)
    else:
        text = path.read_text()
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise HandError(f"{path}: not valid XML ({exc})") from None
    palm = str(doc["palm"])
    links = {ln.get("name") for ln in root.findall("link")}
    if palm not in links:
        raise HandError(f"{p}: field 'palm': no link {palm!r} in {path.name} (links: {', '.join(sorted(links)[:12])}, ...)")
    # Keep the palm and what it carries: the palm becomes the model's root.
    children: dict[str, list[ET.Element]] = {}
    for j in root.findall("joint"):
        children.setdefault(j.find("parent").get("link"), []).append(j)
    keep, todo = {palm}, [palm]
    while todo:
        for j in children.get(todo.pop(), []):
            c = j.find("child").get("link")
            keep.add(c)
            todo.append(c)
    for el in list(root):
        if el.tag == "link" and el.get("name") not in keep:
            root.remove(el)
        elif el.tag == "joint" and (el.find("child").get("link") not in keep or el.find("parent").get("link") not in keep):
            root.remove(el)
        elif el.tag in ("gazebo", "transmission"):
            root.remove(el)
    remap = _mesh_map(doc, p)
    for mesh in root.iter("mesh"):
        fn = mesh.get("filename") or ""
        for src, dst in remap.items():
            if fn.endswith(src):
                mesh.set("filename", fn[: len(fn) - len(src)] + dst)
    xml, assets = _urdf_with_assets(root, path, packages)
    try:
        return mujoco.MjSpec.from_string(xml, assets=assets), assets
    except Exception as exc:
        raise HandError(f"{path}: MuJoCo cannot compile this model ({str(exc).strip().splitlines()[0]})") from None


def _mjcf_source(path: Path, doc: dict, p: Path):
    """The MjSpec of an MJCF hand with its mesh files read (missing visual meshes skipped)."""
    import mujoco

    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:
        raise HandError(f"{path}: MuJoCo cannot parse this model ({str(exc).strip().splitlines()[0]})") from None
    meshdir = path.parent / (spec.meshdir or "")
    remap = _mesh_map(doc, p)
    notes = []
    for mesh in list(spec.meshes):
        if not mesh.file:
            continue
        f = meshdir / remap.get(mesh.file, mesh.file)
        mname = mesh.name or Path(mesh.file).stem
        users = [g for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH and g.meshname == mname]
        if not f.is_file():
            if any(g.contype or g.conaffinity for g in users):
                raise HandError(f"{p}: collision mesh {mesh.file!r} not found at {f}")
            for g in users:
                spec.delete(g)
            notes.append(f"visual mesh {mesh.file} missing: skipped")
            spec.delete(mesh)
            continue
        tm = _read_mesh(f)
        mesh.name = mname
        mesh.file = ""
        mesh.uservert = np.asarray(tm.vertices, float).ravel()
        mesh.userface = np.asarray(tm.faces, np.int32).ravel()
    palm = spec.body(str(doc["palm"]))
    if palm is None:
        names = [b.name for b in spec.bodies if b.name]
        raise HandError(f"{p}: field 'palm': no body {doc['palm']!r} in {path.name} (bodies: {', '.join(names[:12])}, ...)")
    if palm.parent.name != "world":
        # The palm hangs below a forearm or wrist (Shadow's rh_forearm → rh_wrist → rh_palm): its
        # ancestors become frames (their joints and geometry dropped), then every frame is reset so
        # the palm sits at the origin, as the root of the hand.
        chain, b = [], palm.parent
        while b.name != "world":
            chain.append(b)
            b = b.parent
        for c in reversed(chain):
            for el in list(c.joints) + list(c.geoms) + list(c.sites) + list(c.cameras) + list(c.lights):
                spec.delete(el)
            for other in list(c.bodies):
                if other.name != palm.name and other.name not in {x.name for x in chain}:
                    spec.delete(other)
            c.to_frame()
        notes.append(f"palm {palm.name} is carried by {' → '.join(c.name for c in reversed(chain))} in the model: "
                     "those bodies, their joints and their geometry are dropped")
        palm = spec.body(str(doc["palm"]))
    f = palm.frame  # the frames the palm sits in (an MJCF <frame>, or its former ancestors): reset
    while f is not None:
        f.pos, f.quat = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]
        f.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT  # an euler= or axisangle= would still turn it
        f = f.frame
    own = [j.name or "(unnamed)" for j in palm.joints]
    if own:
        for j in list(palm.joints):
            spec.delete(j)
        notes.append(f"the palm's own joints ({', '.join(own)}: they move the palm, not a finger) dropped: the palm is the hand's fixed root")
    for b in list(spec.worldbody.bodies):
        if b.name != palm.name:
            spec.delete(b)
    for g in list(spec.worldbody.geoms):
        spec.delete(g)
    return spec, notes


def _inline_assets(spec, assets: dict[str, bytes]) -> None:
    """URDF meshes given as STL assets → vertices and faces in the spec."""
    import trimesh

    for mesh in spec.meshes:
        if mesh.file and mesh.file in assets:
            tm = trimesh.load(io.BytesIO(assets[mesh.file]), file_type="stl", force="mesh")
            mesh.file = ""
            mesh.uservert = np.asarray(tm.vertices, float).ravel()
            mesh.userface = np.asarray(tm.faces, np.int32).ravel()


def _hull_inertia(points_body: np.ndarray, mass: float | None, density: float):
    """(mass, com, principal inertia, quat wxyz) of the convex hull of points (body frame) at uniform
    density; ``mass`` given → that mass, else ``density`` × volume."""
    import mujoco
    import trimesh

    hull = trimesh.convex.convex_hull(points_body)
    vol = float(hull.volume)
    if vol <= 0:
        return None
    m = float(mass) if mass is not None else density * vol
    hull.density = m / vol
    I = np.asarray(hull.moment_inertia, float)  # about the centre of mass, body axes
    w, V = np.linalg.eigh(I)
    if np.linalg.det(V) < 0:
        V[:, 0] = -V[:, 0]
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(V).ravel())
    return m, np.asarray(hull.center_mass, float), np.maximum(w, 1e-10), q


def _clean(spec, doc: dict, p: Path) -> tuple[object, list[str]]:
    """Drop actuators and the rest; masses and inertias made explicit (read with visuals), visual
    geoms dropped, masses from the YAML or from collision geometry. Returns the spec and notes."""
    import mujoco

    notes: list[str] = []
    notes += _tendon_notes(spec, doc)
    for e in list(spec.equalities):  # equalities on what is gone (tendons, a dropped forearm's joints)
        gone = e.type == mujoco.mjtEq.mjEQ_TENDON or (e.type == mujoco.mjtEq.mjEQ_JOINT and any(
            n and spec.joint(n) is None for n in (e.name1, e.name2)))
        if gone:
            notes.append(f"equality {e.name or e.name1!r} dropped: it acts on a tendon or a joint the hand does not keep")
            spec.delete(e)
    for coll in (spec.actuators, spec.sensors, spec.keys, spec.tendons, spec.excludes, spec.pairs):
        for el in list(coll):
            spec.delete(el)
    for b in spec.bodies:  # sites and cameras do nothing in a trial
        for el in list(b.sites) + list(b.cameras) + list(b.lights):
            spec.delete(el)
    palm = spec.body(str(doc["palm"]))
    palm.pos = [0.0, 0.0, 0.0]
    palm.quat = [1.0, 0.0, 0.0, 0.0]
    palm.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT  # else a palm's euler= or axisangle= stays
    spec.compiler.boundmass = 1e-6
    spec.compiler.boundinertia = 1e-9
    try:
        full = spec.compile()
    except Exception as exc:
        raise HandError(f"{p}: MuJoCo cannot compile the hand ({str(exc).strip().splitlines()[0]})") from None
    total_with_visual = float(full.body_mass[1:].sum())
    visual = [g for g in spec.geoms if not g.contype and not g.conaffinity]
    masses = doc.get("masses") or {}
    if not isinstance(masses, dict) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in masses.values()):
        raise HandError(f"{p}: field 'masses' must map body names to masses in kg (> 0)")
    density = doc.get("density", 1000.0)
    if isinstance(density, bool) or not isinstance(density, (int, float)) or density <= 0:
        raise HandError(f"{p}: field 'density' must be a positive number (kg/m³)")
    for name in masses:
        if spec.body(name) is None:
            raise HandError(f"{p}: field 'masses': no body {name!r} in the hand")
    data = mujoco.MjData(full)
    mujoco.mj_kinematics(full, data)
    collision = [g for g in range(full.ngeom) if full.geom_contype[g] or full.geom_conaffinity[g]]
    for b in spec.bodies:
        if b.name == "world":
            continue
        i = mujoco.mj_name2id(full, mujoco.mjtObj.mjOBJ_BODY, b.name)
        geoms = [g for g in collision if full.geom_bodyid[g] == i]
        m = float(full.body_mass[i])
        given = masses.get(b.name)
        moving = i in _moving(full)
        if given is not None or (m <= 1e-6 and moving and geoms):
            pts = _geom_points(full, data, geoms)
            R, t = data.xmat[i].reshape(3, 3), data.xpos[i]
            res = _hull_inertia((pts - t) @ R, given, float(density)) if len(pts) >= 4 else None
            if res is None:
                raise HandError(f"{p}: body {b.name!r} needs a mass but has no collision geometry with volume: give its inertia in the model")
            mass, com, inertia, quat = res
            if given is not None:
                notes.append(f"{b.name}: mass {mass:.4g} kg from the YAML, inertia from its collision hull at uniform density "
                             f"(the model's: {m:.4g} kg)")
            else:
                notes.append(f"{b.name}: no mass in the model: {mass:.4g} kg from its collision hull at {density:g} kg/m³")
        else:
            mass, com, inertia, quat = m, full.body_ipos[i].copy(), full.body_inertia[i].copy(), full.body_iquat[i].copy()
        b.explicitinertial = True
        b.mass = mass
        b.ipos = com
        b.iquat = quat
        b.inertia = inertia
        b.fullinertia = [np.nan] * 6
    for g in visual:
        spec.delete(g)
    if visual:
        notes.append(f"{len(visual)} visual geoms dropped (never collide); their bodies keep the mass and inertia the model "
                     f"compiles with them ({total_with_visual:.4g} kg in all)")
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    # Bodies that hold nothing (a URDF's sensor frames): dropped.
    changed = True
    while changed:
        changed = False
        for b in list(spec.bodies):
            if (b.name != "world" and b.name != palm.name and not list(b.bodies) and not list(b.geoms)
                    and not list(b.joints) and b.mass <= 1e-6):
                spec.delete(b)
                changed = True
    return spec, notes


def _tendon_notes(spec, doc: dict) -> list[str]:
    """What dropping the model's tendons (with the actuators) loses, in notes: a tendon an actuator
    drives couples the joints it spans (Shadow's fixed J1 + J2, the Aero hand's spatial cables),
    which then move independently unless the YAML's ``mimic`` couples them; a tendon with stiffness
    is a return spring (the trial's position servos hold the joints instead)."""
    import mujoco

    driven = {a.target for a in spec.actuators if a.trntype == mujoco.mjtTrn.mjTRN_TENDON}
    mimic = doc.get("mimic") or {}
    notes, springs = [], []
    for t in spec.tendons:
        name = t.name or "(unnamed)"
        fixed = [(w.target.name, float(w.coef)) for w in t.path if w.type == mujoco.mjtWrap.mjWRAP_JOINT]
        if fixed:
            spanned = [j for j, _ in fixed]
            what = " + ".join(f"{c:g}·{j}" if c != 1 else j for j, c in fixed)
        else:  # spatial: the joints between the bodies its sites and wrapping geoms ride on
            bodies = [w.target.parent for w in t.path if w.target is not None and hasattr(w.target, "parent")]
            chains = []
            for b in bodies:
                chain = []
                while b is not None and b.name != "world":
                    chain.append(b)
                    b = b.parent
                chains.append(chain)
            common = set.intersection(*({x.name for x in c} for c in chains)) if chains else set()
            spanned = []
            for c in chains:
                for b in c:
                    if b.name in common:
                        break
                    spanned += [j.name for j in b.joints if j.name not in spanned]
            what = "spatial: " + (", ".join(spanned) or "no joint")
        if t.name in driven and spanned:
            coupled = any(j in mimic for j in spanned)
            notes.append(f"tendon {name} ({what}) dropped with its actuator: " + (
                "field 'mimic' couples its joints" if coupled else "its joints move independently unless field 'mimic' couples them"))
        elif np.any(np.asarray(t.stiffness, float) > 0):
            springs.append(name)
    if springs:
        notes.append(f"{len(springs)} spring tendons dropped ({', '.join(springs[:4])}{', ...' if len(springs) > 4 else ''}): "
                     "the trial's position servos hold the joints")
    return notes


def _add_mimics(spec, doc: dict, p: Path) -> list[str]:
    """The YAML's ``mimic``: ``{FOLLOWER: LEADER}`` or ``{FOLLOWER: [LEADER, multiplier, offset]}``
    (``q − q0 = offset + multiplier · (q_LEADER − q0_LEADER)``), added as joint equalities: what a
    URDF's ``<mimic>`` compiles to. For joints the model couples otherwise (Shadow's distal and
    middle joints share one tendon actuator, which the loader drops with the actuators)."""
    import mujoco

    v = doc.get("mimic")
    if v is None:
        return []
    if not isinstance(v, dict) or not v:
        raise HandError(f"{p}: field 'mimic' must map a joint to the joint it follows (FOLLOWER: LEADER, or FOLLOWER: [LEADER, multiplier, offset])")
    kept = [j.name for j in spec.joints if j.type in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)]
    already = {e.name1 for e in spec.equalities if e.type == mujoco.mjtEq.mjEQ_JOINT}
    notes = []
    for follower, x in v.items():
        x = [x] if isinstance(x, str) else x
        if not (isinstance(x, list) and 1 <= len(x) <= 3 and isinstance(x[0], str)):
            raise HandError(f"{p}: field 'mimic': {follower} must be LEADER or [LEADER, multiplier, offset], got {x!r}")
        lead = x[0]
        mult = _num(x[1], f"field 'mimic': {follower}'s multiplier", p) if len(x) > 1 else 1.0
        off = _num(x[2], f"field 'mimic': {follower}'s offset", p) if len(x) > 2 else 0.0
        for name in (follower, lead):
            if name not in kept:
                raise HandError(f"{p}: field 'mimic': no hinge or slide joint {name!r} in the hand (joints: {', '.join(kept)})")
        if follower == lead or follower in already:
            raise HandError(f"{p}: field 'mimic': {follower} already follows a joint (or itself)")
        already.add(follower)
        spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=str(follower), name2=lead,
                          data=[off, mult] + [0.0] * 10, objtype=mujoco.mjtObj.mjOBJ_JOINT)
        notes.append(f"{follower} follows {lead} (field 'mimic': q = {off:g} + {mult:g}·q_{lead})")
    return notes


def _moving(model) -> set[int]:
    out = set()
    for b in range(1, model.nbody):
        c = b
        while c:
            if model.body_jntnum[c]:
                out.add(b)
                break
            c = int(model.body_parentid[c])
    return out


# --------------------------------------------------------------------------- the YAML
def _num(v, what: str, p: Path) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise HandError(f"{p}: {what} must be a number, got {v!r}")
    return float(v)


def _expand(patterns, joints: tuple[str, ...], what: str, p: Path) -> list[str]:
    """Joint names or glob patterns (``ffj*``) → actuated joint names; an unmatched name is an error."""
    out = []
    for pat in patterns:
        hit = [j for j in joints if fnmatch.fnmatchcase(j, str(pat))]
        if not hit:
            raise HandError(f"{p}: {what}: no actuated joint {pat!r} (joints: {', '.join(joints)})")
        out += [j for j in hit if j not in out]
    return out


def _per_joint(v, joints: tuple[str, ...], what: str, p: Path) -> dict[str, object]:
    """A mapping joint name/glob → value, expanded (later entries win)."""
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise HandError(f"{p}: field {what!r} must map joint names (or patterns) to values")
    out = {}
    for pat, x in v.items():
        for j in _expand([pat], joints, f"field {what!r}", p):
            out[j] = x
    return out


def load_hand(path: str | os.PathLike) -> HandSpec:
    """Read a hand YAML and its model. Raises :class:`HandError` (one line) on anything wrong."""
    st = Path(path).resolve()
    if not st.is_file():
        raise HandError(f"{path}: hand file not found")
    s = st.stat()
    return _cached(str(st), s.st_mtime_ns, s.st_size)


@functools.lru_cache(maxsize=16)
def _cached(path: str, mtime_ns: int, size: int) -> HandSpec:
    return _load(Path(path))


def load_any_gripper(spec=None):
    """A :class:`HandSpec` for a hand YAML (:func:`is_hand_file`), else
    :func:`qdgset.grippers.load.load_gripper`'s :class:`~qdgset.grippers.spec.GripperSpec` (a
    built-in name, a parallel-jaw spec file or a spec; None = the Panda): what ``--gripper`` takes."""
    if isinstance(spec, HandSpec):
        return spec
    if spec is not None and not hasattr(spec, "acronym_type") and is_hand_file(spec):
        return load_hand(spec)
    return load_gripper(spec)


def canonical_any_gripper(value: str) -> str:
    """How a config or a record names what ``--gripper`` took: a hand YAML's absolute path (the file
    is read and checked), else :func:`qdgset.grippers.load.canonical_gripper`'s name or path."""
    if is_hand_file(value):
        load_hand(value)
        return str(Path(value).resolve())
    return canonical_gripper(value)


def is_hand_file(path: str | os.PathLike) -> bool:
    """True for a YAML file that describes a hand (it has the ``synergies``, ``effort`` or ``thumb``
    field a gripper spec lacks, or ``kind: hand``)."""
    p = Path(path)
    if p.suffix.lower() not in (".yaml", ".yml") or not p.is_file():
        return False
    import yaml

    try:
        doc = yaml.safe_load(p.read_text())
    except yaml.YAMLError:
        return False
    return isinstance(doc, dict) and ("effort" in doc or "synergies" in doc or "preshape" in doc)


def _model_path(doc: dict, p: Path, packages: dict[str, Path]) -> Path:

    m = doc["model"]
    if not (isinstance(m, str) and m):
        raise HandError(f"{p}: field 'model' must be a file name")
    m = os.path.expandvars(m)
    if "$" in m:
        raise HandError(f"{p}: field 'model': {doc['model']!r} names an environment variable that is not set")
    if m.startswith("package://"):
        return resolve_package_url(m, packages, f"{p}: field 'model'").resolve()
    f = (p.parent / os.path.expanduser(m)).resolve()
    if not f.is_file():
        raise HandError(f"{p}: field 'model': {f} not found")
    return f


def _load(p: Path) -> HandSpec:
    import mujoco
    import yaml


    try:
        doc = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise HandError(f"{p}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, dict):
        raise HandError(f"{p}: a hand file is a YAML mapping (name, model, palm, frame, effort, ...)")
    missing = [k for k in _REQUIRED if k not in doc]
    if missing:
        raise HandError(f"{p}: hand file lacks field {missing[0]!r} (required: {', '.join(_REQUIRED)})")
    unknown = sorted(set(doc) - _KNOWN)
    if unknown:
        raise HandError(f"{p}: unknown hand field {unknown[0]!r} (known: {', '.join(sorted(_KNOWN))})")
    pk = doc.get("packages")
    if isinstance(pk, dict):
        pk = {k: os.path.expandvars(v) if isinstance(v, str) else v for k, v in pk.items()}
    packages = package_folders(pk, p)
    model_path = _model_path(doc, p, packages)
    own = package_root(model_path)
    if own is not None and own[0] not in packages:
        packages[own[0]] = own[1]
    frame = doc["frame"]
    if not isinstance(frame, dict) or set(frame) - {"origin", "approach", "closing"}:
        raise HandError(f"{p}: field 'frame' must be a mapping with origin, approach and closing")
    T_palm_G = _grasp_frame(frame, p)

    notes: list[str] = []
    suffix = model_path.suffix.lower()
    if suffix in (".urdf", ".xacro"):
        spec, assets = _urdf_source(model_path, doc, p, packages)
        _inline_assets(spec, assets)
    elif suffix == ".xml":
        spec, notes = _mjcf_source(model_path, doc, p)
    else:
        raise HandError(f"{p}: field 'model': {model_path.name} is neither MJCF (.xml) nor URDF (.urdf, .xacro)")
    spec, more = _clean(spec, doc, p)
    notes += more
    notes += _add_mimics(spec, doc, p)
    try:
        model = spec.compile()
    except Exception as exc:
        raise HandError(f"{p}: MuJoCo cannot compile the hand ({str(exc).strip().splitlines()[0]})") from None
    xml = spec.to_xml()

    # Joints: every hinge or slide that is not a mimic, unless the YAML lists them.
    mm = mimics(model)
    all_joints = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)
                       if int(model.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)) and j not in mm)
    if "joints" in doc:
        js = doc["joints"]
        if not (isinstance(js, list) and js and all(isinstance(x, str) for x in js)):
            raise HandError(f"{p}: field 'joints' must list the actuated joints' names")
        names = []
        for x in js:
            if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, x) < 0:
                raise HandError(f"{p}: field 'joints': the model has no joint {x!r} (joints: {', '.join(all_joints)})")
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, x)
            if j in mm:
                raise HandError(f"{p}: field 'joints': {x!r} follows another joint (a mimic): list the joint it follows")
            names.append(x)
        joints = tuple(names)
    else:
        joints = all_joints
    if not joints:
        raise HandError(f"{p}: the hand has no actuated joints")
    jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in joints]
    ranges = np.array([model.jnt_range[j] if model.jnt_limited[j] else (np.nan, np.nan) for j in jid], float)
    for j, r in _per_joint(doc.get("limits"), joints, "limits", p).items():
        if not (isinstance(r, list) and len(r) == 2 and r[0] < r[1]):
            raise HandError(f"{p}: field 'limits': {j} must be [lower, upper]")
        ranges[joints.index(j)] = [_num(r[0], "a limit", p), _num(r[1], "a limit", p)]
    for j, r in zip(joints, ranges):
        if not np.all(np.isfinite(r)) or r[1] <= r[0]:
            raise HandError(f"{p}: joint {j!r} has no range in the model: give it in field 'limits'")

    # Effort: every actuated joint needs one, with its source.
    eff = _per_joint(doc["effort"], joints, "effort", p)
    effort, effort_src = [], []
    for j in joints:
        if j not in eff:
            raise HandError(f"{p}: field 'effort' gives no torque limit for joint {j!r} (each joint needs [value, source])")
        v = eff[j]
        if not (isinstance(v, list) and len(v) == 2 and isinstance(v[1], str) and v[1].strip()):
            raise HandError(f"{p}: field 'effort': {j} must be [value, 'where the value comes from'], got {v!r}")
        x = _num(v[0], f"field 'effort': {j}", p)
        if x <= 0:
            raise HandError(f"{p}: field 'effort': {j} must be positive")
        effort.append(x)
        effort_src.append(" ".join(v[1].split()))

    # Pre-shape: YAML values, else the model's reference pose clipped into range.
    pre = np.clip(np.array([model.qpos0[model.jnt_qposadr[j]] for j in jid]), ranges[:, 0], ranges[:, 1])
    for j, v in _per_joint(doc.get("preshape"), joints, "preshape", p).items():
        pre[joints.index(j)] = _num(v, f"field 'preshape': {j}", p)
    bad = [j for j, v, r in zip(joints, pre, ranges) if not r[0] - 1e-9 <= v <= r[1] + 1e-9]
    if bad:
        i = joints.index(bad[0])
        raise HandError(f"{p}: field 'preshape': {bad[0]} = {pre[i]:g} lies outside its range [{ranges[i][0]:g}, {ranges[i][1]:g}]")

    fingers = _fingers(model, doc, p, str(doc["palm"]), joints)
    if len(fingers) < 2:
        raise HandError(f"{p}: a hand needs at least two fingers that can oppose each other; this one has {len(fingers)}")
    thumb = doc.get("thumb")
    names = [f.name for f in fingers]
    if thumb is not None and thumb not in names:
        raise HandError(f"{p}: field 'thumb': no finger {thumb!r} (fingers: {', '.join(names)})")
    opposition = tuple((thumb, n) for n in names if n != thumb) if thumb else tuple(
        (a, b) for i, a in enumerate(names) for b in names[i + 1:])
    closed = _per_joint(doc.get("closed"), joints, "closed", p)
    synergies = _synergies(doc, p, joints, ranges, pre, fingers, thumb, closed, model, T_palm_G)
    spread = doc.get("spread")
    if spread is not None:
        if not isinstance(spread, str) or spread not in joints:
            raise HandError(f"{p}: field 'spread': {spread!r} is not an actuated joint (joints: {', '.join(joints)})")
        used = [s.name for s in synergies if spread in s.joints]
        if used:
            raise HandError(f"{p}: field 'spread': {spread} is moved by synergy {used[0]!r}; a spread joint is held while closing")
    spec_ = HandSpec(
        name=str(doc["name"]), type=str(doc.get("type", doc["name"])), description=str(doc.get("description", "")),
        path=p, model_path=model_path, palm=str(doc["palm"]), T_palm_G=T_palm_G, joints=joints, ranges=ranges,
        effort=np.array(effort), effort_source=tuple(effort_src), preshape=pre, fingers=fingers, thumb=thumb,
        opposition=opposition, synergies=synergies, mass=float(model.body_mass[1:].sum()), spread=spread,
        sources={str(k): str(v) for k, v in (doc.get("sources") or {}).items()},
        notes=tuple(notes) + tuple(str(n) for n in (doc.get("notes") or [])), _xml=xml,
    )
    if spec_.span < 0.005:
        raise HandError(f"{p}: no opposing pair of fingertips gets ahead of the palm face as the synergies close (span "
                        f"{spec_.span * 1000:.0f} mm): frame.approach must point out of the palm face, the side the fingers "
                        "close towards, and frame.origin lie on that face")
    return spec_


def _fingers(model, doc: dict, p: Path, palm: str, joints: tuple[str, ...]) -> tuple[Finger, ...]:
    """Fingers: each body carried by the palm (directly or through fixed bodies) with joints below
    it; named by the YAML's ``fingers`` (name → root body), else by their root bodies."""
    import mujoco

    pb = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, palm)
    jb = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j): j for j in joints}
    roots = []

    def walk(b: int) -> None:
        for c in range(1, model.nbody):
            if int(model.body_parentid[c]) != b or c == b:
                continue
            sub = _descendants(model, c)
            if model.body_jntnum[c]:
                roots.append(c)
            elif any(model.body_jntnum[x] for x in sub):
                walk(c)

    walk(pb)
    given = doc.get("fingers")
    if given is not None and not (isinstance(given, dict) and all(isinstance(k, str) and isinstance(v, str) for k, v in given.items())):
        raise HandError(f"{p}: field 'fingers' must map finger names to their root bodies (the first body a finger joint moves)")
    by_body = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, r): r for r in roots}
    names = {}
    for fname, body in (given or {}).items():
        if body not in by_body:
            raise HandError(f"{p}: field 'fingers': {fname}: {body!r} is not a finger's root body (roots: {', '.join(by_body)})")
        names[body] = fname
    out = []
    for r in roots:
        bname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, r)
        sub = _descendants(model, r)
        fj = tuple(n for j, n in jb.items() if int(model.jnt_bodyid[j]) in sub)
        if not fj:
            continue
        out.append(Finger(names.get(bname, bname), bname,
                          tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in sub), fj))
    return tuple(out)


def _closing_target(model, joints, ranges, pre, j: str, finger: Finger, centre: np.ndarray) -> float:
    """A joint's closed value when the YAML gives none: the end of its range towards which a small
    step (a tenth of the range) from the pre-shape brings the fingertip nearer the centre of the
    fingertips (by 2 mm or more); the pre-shape value where neither direction does."""
    import mujoco

    d = mujoco.MjData(model)
    i = joints.index(j)
    tipb = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, finger.bodies[-1])

    def dist(v: float) -> float:
        q = pre.copy()
        q[i] = np.clip(v, *ranges[i])
        d.qpos[:] = full_qpos(model, joints, q)
        mujoco.mj_kinematics(model, d)
        return float(np.linalg.norm(d.xpos[tipb] - centre))

    step = 0.1 * float(ranges[i][1] - ranges[i][0])
    base, down, up = dist(pre[i]), dist(pre[i] - step), dist(pre[i] + step)
    if min(down, up) > base - 0.002:
        return float(pre[i])
    return float(ranges[i][0] if down < up else ranges[i][1])


def _synergies(doc, p, joints, ranges, pre, fingers, thumb, closed, model, T_palm_G) -> tuple[Synergy, ...]:
    import mujoco

    given = doc.get("synergies")
    out = []
    fj = {f.name: f for f in fingers}
    if given is not None:
        if not (isinstance(given, dict) and given):
            raise HandError(f"{p}: field 'synergies' must map synergy names to their joints")
        for name, js in given.items():
            if not isinstance(js, dict) or not js:
                raise HandError(f"{p}: synergy {name!r} has no joints (give joint: [open, closed] for each)")
            jm = _per_joint(js, joints, f"synergies.{name}", p)
            names, o, c = [], [], []
            for j, v in jm.items():
                i = joints.index(j)
                if isinstance(v, (int, float)) and not isinstance(v, bool):
                    v = [float(pre[i]), float(v)]
                if not (isinstance(v, list) and len(v) == 2):
                    raise HandError(f"{p}: synergy {name!r}: {j} must be [open, closed] or a closed value")
                a, b = _num(v[0], f"synergy {name!r}: {j}", p), _num(v[1], f"synergy {name!r}: {j}", p)
                for x in (a, b):
                    if not ranges[i][0] - 1e-9 <= x <= ranges[i][1] + 1e-9:
                        raise HandError(f"{p}: synergy {name!r}: {j} = {x:g} lies outside its range [{ranges[i][0]:g}, {ranges[i][1]:g}]")
                names.append(j)
                o.append(a)
                c.append(b)
            fs = tuple(f.name for f in fingers if set(f.joints) & set(names))
            out.append(Synergy(str(name), tuple(names), tuple(o), tuple(c), fs))
        return tuple(out)
    # Derived: thumb + index, thumb + middle, thumb + index + middle, all; no thumb: all fingers.
    d = mujoco.MjData(model)
    d.qpos[:] = full_qpos(model, joints, pre)
    mujoco.mj_kinematics(model, d)
    root = {f.name: d.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f.root)].copy() for f in fingers}
    tips = {f.name: d.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f.bodies[-1])].copy() for f in fingers}
    # The point the fingers close towards: the centre of the fingertips, lifted ahead of the palm
    # face by half the mean finger length (a flat hand's fingertips lie in the palm's plane: their
    # own centre is no place to close towards: flexing takes every tip away from it).
    T_G_palm = np.linalg.inv(T_palm_G)
    tips_G = np.array([T_G_palm[:3, :3] @ x + T_G_palm[:3, 3] for x in tips.values()])
    length = float(np.mean([np.linalg.norm(tips[n] - root[n]) for n in tips]))
    c_G = tips_G.mean(axis=0)
    c_G[2] = max(c_G[2], 0.0) + 0.5 * length
    centre = T_palm_G[:3, :3] @ c_G + T_palm_G[:3, 3]
    target = dict(closed)
    for f in fingers:
        for j in f.joints:
            if j not in target:
                target[j] = _closing_target(model, joints, ranges, pre, j, f, centre)
    groups: list[tuple[str, tuple[str, ...]]] = []
    if thumb:
        others = [f.name for f in fingers if f.name != thumb]
        order = sorted(others, key=lambda n: np.linalg.norm(root[n] - root[thumb]))
        index = "index" if "index" in others else order[0]
        middle = "middle" if "middle" in others else (next((n for n in order if n != index), None))
        groups.append(("pinch", (thumb, index)))
        if middle:
            groups.append(("pinch_middle", (thumb, middle)))
            groups.append(("tripod", (thumb, index, middle)))
        if len(fingers) > 3:
            groups.append(("power", tuple(f.name for f in fingers)))
    else:
        groups.append(("all", tuple(f.name for f in fingers)))
    for name, fs in groups:
        js = [j for n in fs for j in fj[n].joints if abs(target[j] - pre[joints.index(j)]) > 1e-9]
        if not js:
            raise HandError(f"{p}: derived synergy {name!r} moves no joint: give 'closed' values or 'synergies'")
        out.append(Synergy(name, tuple(js), tuple(float(pre[joints.index(j)]) for j in js),
                           tuple(float(target[j]) for j in js), fs, derived=True))
    return tuple(out)
