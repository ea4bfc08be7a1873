"""Grippers by name or from a spec file: a small YAML that names a URDF or MJCF model's palm, finger
joints and grasp frame (docs/grippers.md, "A spec file").

The model is compiled by MuJoCo (URDF and MJCF alike), so joint axes, ranges, link placements and
mesh scales are read the way a simulator reads them. URDF mesh files may be relative, absolute,
``file://``, ``package://PKG/...`` or ``package://pybullet_data/...`` (pip's pybullet_data); any
format trimesh reads is accepted (converted to STL for MuJoCo). Each rigid group (the palm link and
everything fixed to it; each finger link and everything fixed to it) becomes one convex hull.

Fingers are two prismatic joints moving along the grasp frame's closing axis with equal travel (the
engines move them symmetrically, as one drive does; a URDF ``mimic`` is not needed), or the two
cranks of a parallel linkage (revolute finger joints whose pad links are named in the spec's
``pads``, docs/grippers.md). Other linkages are refused with that reason.
"""

from __future__ import annotations

import functools
import io
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from qdgset.errors import ConfigError, MeshError
from qdgset.grippers.panda import HandGeometry
from qdgset.grippers.spec import GripperSpec, pad_vertices, panda_spec
from qdgset.objects.formats import read_mesh_file
from qdgset.objects.urdf import resolve_urdf_path

DATA_DIR = Path(__file__).parent / "data"
#: Built-in grippers: name → spec file in ``qdgset/grippers/data`` (the Panda is built in code).
BUILTIN = {"panda": None, "wsg50": "wsg50.yaml", "xarm": "xarm.yaml"}
ALIASES = {"franka": "panda", "franka_panda": "panda", "wsg_50": "wsg50", "wsg-50": "wsg50"}
DEFAULT_GRIPPER = "panda"
_REQUIRED = ("name", "model", "palm", "fingers", "grasp_force", "close_speed")
_KNOWN = set(_REQUIRED) | {"type", "description", "frame", "tcp_z", "hand_mass", "finger_mass", "sources", "pads",
                           "knuckle_mass"}


def gripper_names() -> list[str]:
    """Names of the built-in grippers."""
    return list(BUILTIN)


def load_gripper(spec: "str | os.PathLike | GripperSpec | None" = None) -> GripperSpec:
    """A :class:`GripperSpec` from a built-in name (``panda``, ``wsg50``), a spec file path, or a spec
    (returned as is); None = the Panda. Raises :class:`ConfigError` naming the field at fault."""
    if spec is None:
        return panda_spec()
    if isinstance(spec, GripperSpec):
        return spec
    s = str(spec)
    key = ALIASES.get(s.lower(), s.lower())
    if key in BUILTIN:
        return panda_spec() if BUILTIN[key] is None else _builtin(key)
    p = Path(s)
    if p.suffix.lower() in (".yaml", ".yml") or p.exists():
        try:
            st = p.resolve().stat()
        except OSError:
            return load_spec_file(p)  # raises the clear error
        return _cached_spec_file(str(p.resolve()), st.st_mtime_ns, st.st_size)
    raise ConfigError(f"unknown gripper {s!r}: give a built-in ({', '.join(BUILTIN)}) or a spec file (.yaml)")


@functools.lru_cache(maxsize=None)
def _builtin(name: str) -> GripperSpec:
    return load_spec_file(DATA_DIR / BUILTIN[name], builtin=True)


@functools.lru_cache(maxsize=32)
def _cached_spec_file(path: str, mtime_ns: int, size: int) -> GripperSpec:
    """A spec file read once per version of the file (its path, modification time and size)."""
    return load_spec_file(path)


def canonical_gripper(value: str) -> str:
    """How a config records a gripper: a built-in's name (aliases resolved), or a spec file's
    absolute path. Raises ConfigError for an unknown name or a bad spec."""
    spec = load_gripper(value)
    key = ALIASES.get(str(value).lower(), str(value).lower())
    return spec.name if key in BUILTIN else str(Path(value).resolve())


def load_spec_file(path: str | os.PathLike, *, builtin: bool = False) -> GripperSpec:
    """Read a gripper spec file (YAML) and the model it names. A user's spec may not take a
    built-in gripper's name (files and catalogs tell grippers apart by name)."""
    import yaml

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: gripper spec file not found")
    try:
        doc = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML ({str(exc).splitlines()[0]})") from exc
    if not isinstance(doc, dict):
        raise ConfigError(f"{p}: a gripper spec is a YAML mapping (name, model, palm, fingers, ...)")
    missing = [k for k in _REQUIRED if k not in doc]
    if missing:
        raise ConfigError(f"{p}: gripper spec lacks field {missing[0]!r} (required: {', '.join(_REQUIRED)})")
    unknown = sorted(set(doc) - _KNOWN)
    if unknown:
        raise ConfigError(f"{p}: unknown gripper spec field {unknown[0]!r} (known: {', '.join(sorted(_KNOWN))})")
    for key in ("name", "model", "palm", "type", "description"):
        if key in doc and not (isinstance(doc[key], str) and doc[key]):
            raise ConfigError(f"{p}: field {key!r} must be a non-empty string, got {doc[key]!r}")
    if not builtin and (doc["name"].lower() in BUILTIN or doc["name"].lower() in ALIASES):
        raise ConfigError(f"{p}: field 'name': {doc['name']!r} is a built-in gripper's name; give yours another")
    if "sources" in doc and not isinstance(doc["sources"], dict):
        raise ConfigError(f"{p}: field 'sources' must be a mapping (what: where it comes from), got {doc['sources']!r}")
    fingers = doc["fingers"]
    if not (isinstance(fingers, list) and len(fingers) == 2 and all(isinstance(f, str) for f in fingers)):
        raise ConfigError(f"{p}: field 'fingers' must list the two finger joints' names, got {fingers!r}")
    model_path = (p.parent / str(doc["model"])).resolve()
    if not model_path.is_file():
        raise ConfigError(f"{p}: field 'model': {model_path} not found")
    frame = doc.get("frame") or {}
    if not isinstance(frame, dict):
        raise ConfigError(f"{p}: field 'frame' must be a mapping with origin, approach and closing")
    bad = sorted(set(frame) - {"origin", "approach", "closing"})
    if bad:
        raise ConfigError(f"{p}: unknown field 'frame.{bad[0]}' (known: origin, approach, closing)")
    T_palm_G = _grasp_frame(frame, p)
    model = _compile(model_path)
    return _spec_from_model(model, doc, T_palm_G, p, model_path)


def _vec(v, field: str, p: Path, default=None) -> np.ndarray:
    if v is None:
        if default is None:
            raise ConfigError(f"{p}: gripper spec lacks field {field!r}")
        return np.asarray(default, float)
    try:
        a = np.asarray(v, dtype=float).reshape(3)
    except (TypeError, ValueError):
        raise ConfigError(f"{p}: field {field!r} must be three numbers, got {v!r}") from None
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{p}: field {field!r} must be finite, got {v!r}")
    return a


def _grasp_frame(frame: dict, p: Path) -> np.ndarray:
    """``T_palm_G`` from the spec's frame: origin (palm link frame, m), approach (+z), closing (+x)."""
    o = _vec(frame.get("origin"), "frame.origin", p, [0, 0, 0])
    z = _vec(frame.get("approach"), "frame.approach", p, [0, 0, 1])
    x = _vec(frame.get("closing"), "frame.closing", p, [1, 0, 0])
    for name, v in (("frame.approach", z), ("frame.closing", x)):
        if np.linalg.norm(v) < 1e-9:
            raise ConfigError(f"{p}: field {name!r} is a zero vector")
    z, x = z / np.linalg.norm(z), x / np.linalg.norm(x)
    if abs(float(z @ x)) > np.sin(np.deg2rad(1.0)):
        raise ConfigError(f"{p}: inconsistent axes: frame.approach {z.round(3).tolist()} and frame.closing "
                          f"{x.round(3).tolist()} are not perpendicular")
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = o
    return T


def _urdf_with_assets(path: Path) -> tuple[str, dict[str, bytes]]:
    """The URDF's text with every mesh replaced by an STL asset MuJoCo can read, and those assets."""
    import trimesh


    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ConfigError(f"{path}: not valid XML ({exc})") from exc
    assets: dict[str, bytes] = {}
    for k, mesh in enumerate(root.iter("mesh")):
        fn = mesh.get("filename") or ""
        if fn.startswith("package://pybullet_data/"):
            import pybullet_data

            f = Path(pybullet_data.getDataPath()) / fn[len("package://pybullet_data/"):]
            if not f.is_file():
                raise MeshError(f"{path}: mesh {fn!r} not found in pybullet_data")
        else:
            f = resolve_urdf_path(fn, path)
        m = read_mesh_file(f)
        buf = io.BytesIO()
        trimesh.exchange.export.export_mesh(m, buf, file_type="stl")
        name = f"mesh{k}.stl"
        assets[name] = buf.getvalue()
        mesh.set("filename", name)
    # Keep every link a body (fixed children are grouped below) and read collision geometry only.
    ext = ET.SubElement(root, "mujoco")
    ET.SubElement(ext, "compiler", {"fusestatic": "false", "discardvisual": "true", "strippath": "true"})
    return ET.tostring(root, encoding="unicode"), assets


def _compile(path: Path):
    import mujoco

    try:
        if path.suffix.lower() == ".urdf":
            xml, assets = _urdf_with_assets(path)
            return mujoco.MjModel.from_xml_string(xml, assets)
        return mujoco.MjModel.from_xml_path(str(path))
    except (ConfigError, MeshError):
        raise
    except Exception as exc:  # MuJoCo's compiler errors are ValueErrors with a message
        raise ConfigError(f"{path}: MuJoCo cannot compile this model ({str(exc).strip().splitlines()[0]})") from exc


def _group(model, root: int) -> list[int]:
    """``root`` and every body fixed to it (no joint), recursively."""
    out = [root]
    for b in range(1, model.nbody):
        if b in out:
            continue
        chain, c = [], b
        while c not in out and c != 0 and model.body_jntnum[c] == 0:
            chain.append(c)
            c = int(model.body_parentid[c])
        if c in out:
            out += chain
    return sorted(set(out))


def _geom_points(model, data, geoms: list[int]) -> np.ndarray:
    """Points (world frame) covering the geoms' surfaces: mesh vertices, box corners, sampled primitives."""
    import mujoco

    pts = []
    for g in geoms:
        R = data.geom_xmat[g].reshape(3, 3)
        t = data.geom_xpos[g]
        typ = model.geom_type[g]
        s = model.geom_size[g]
        if typ == mujoco.mjtGeom.mjGEOM_MESH:
            mid = model.geom_dataid[g]
            a, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
            local = model.mesh_vert[a:a + n].astype(float)
        elif typ == mujoco.mjtGeom.mjGEOM_BOX:
            local = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float) * s
        elif typ in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE,
                     mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_ELLIPSOID):
            u = np.linspace(0, 2 * np.pi, 16, endpoint=False)
            ring = np.stack([np.cos(u), np.sin(u), np.zeros_like(u)], 1)
            r = s[0]
            if typ == mujoco.mjtGeom.mjGEOM_SPHERE:
                local = np.concatenate([ring * r, (ring[:, [0, 2, 1]]) * r, ring[:, [2, 0, 1]] * r])
            elif typ == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
                local = np.concatenate([ring, ring[:, [0, 2, 1]], ring[:, [2, 0, 1]]]) * s
            else:
                h = s[1] + (r if typ == mujoco.mjtGeom.mjGEOM_CAPSULE else 0.0)
                local = np.concatenate([ring * r + [0, 0, h], ring * r - [0, 0, h]])
        else:
            continue  # planes, height fields: not hand geometry
        pts.append(local @ R.T + t)
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def _hull(points: np.ndarray, what: str, p: Path) -> np.ndarray:
    from scipy.spatial import ConvexHull, QhullError

    if len(points) < 4:
        raise ConfigError(f"{p}: {what} has no collision geometry")
    try:
        h = ConvexHull(points)
    except QhullError:
        raise ConfigError(f"{p}: {what}'s collision geometry is flat or degenerate") from None
    return np.asarray(points[h.vertices], float)


def _faces(vertices: np.ndarray) -> np.ndarray:
    from scipy.spatial import ConvexHull

    return np.asarray(ConvexHull(vertices).simplices)


def _top_at_centre(hull: np.ndarray) -> float:
    """Height of a convex hull's top surface above the point (0, 0) (its max z if it misses the axis)."""
    from scipy.spatial import ConvexHull

    eq = ConvexHull(hull).equations  # a·p + d <= 0 inside; on the axis a·p = a_z·z
    up, down, side = eq[:, 2] > 1e-9, eq[:, 2] < -1e-9, np.abs(eq[:, 2]) <= 1e-9
    if not up.any() or np.any(eq[side, 3] > 0):
        return float(hull[:, 2].max())
    top = float(np.min(-eq[up, 3] / eq[up, 2]))
    bottom = float(np.max(-eq[down, 3] / eq[down, 2])) if down.any() else -np.inf
    return top if top >= bottom else float(hull[:, 2].max())


def _spec_from_model(model, doc: dict, T_palm_G: np.ndarray, p: Path, model_path: Path) -> GripperSpec:
    import mujoco

    data = mujoco.MjData(model)
    palm_name = str(doc["palm"])
    palm = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, palm_name)
    if palm < 0:
        bodies = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, model.nbody)]
        raise ConfigError(f"{p}: field 'palm': no link {palm_name!r} in {model_path.name} (links: {', '.join(map(str, bodies))})")
    joints = []
    for name in doc["fingers"]:
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if j < 0:
            names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(model.njnt)]
            raise ConfigError(f"{p}: field 'fingers': no joint {name!r} in {model_path.name} (joints: {', '.join(map(str, names))})")
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE and not doc.get("pads"):
            raise ConfigError(f"{p}: finger joint {name!r} is revolute: a linkage gripper's spec also names the "
                              "joints of the pad links in field 'pads' (docs/grippers.md); other linkages are not supported")
        if int(model.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE)):
            raise ConfigError(f"{p}: finger joint {name!r} must be prismatic, or the crank of a parallel linkage")
        if not model.jnt_limited[j]:
            raise ConfigError(f"{p}: zero opening: finger joint {name!r} has no travel (its limits are "
                              "missing or equal): give its range in the model")
        joints.append(j)
    # Grasp frame in the world of the compiled model.
    mujoco.mj_kinematics(model, data)
    T_w_palm = np.eye(4)
    T_w_palm[:3, :3] = data.xmat[palm].reshape(3, 3)
    T_w_palm[:3, 3] = data.xpos[palm]
    T_G_w = np.linalg.inv(T_w_palm @ T_palm_G)

    def in_G(pts: np.ndarray) -> np.ndarray:
        return pts @ T_G_w[:3, :3].T + T_G_w[:3, 3]

    def group_points(root: int, qpos: np.ndarray) -> np.ndarray:
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] in _group(model, root)]
        return in_G(_geom_points(model, data, geoms))

    q0 = model.qpos0.copy()
    kinds = {int(model.jnt_type[j]) for j in joints}
    if kinds == {int(mujoco.mjtJoint.mjJNT_HINGE)}:
        return _linkage_spec(model, data, doc, joints, palm, palm_name, T_G_w, in_G, group_points, p, model_path)
    if len(kinds) > 1:
        raise ConfigError(f"{p}: inconsistent axes: one finger joint is prismatic and the other revolute")
    if doc.get("pads"):
        raise ConfigError(f"{p}: field 'pads' is for parallel-linkage grippers (revolute finger joints) only")
    fingers = []
    for j, name in zip(joints, doc["fingers"]):
        body = int(model.jnt_bodyid[j])
        if body in _group(model, palm):
            raise ConfigError(f"{p}: finger joint {name!r} moves the palm link itself")
        lo, hi = (float(v) for v in model.jnt_range[j])
        adr = model.jnt_qposadr[j]
        q_lo, q_hi = q0.copy(), q0.copy()
        q_lo[adr], q_hi[adr] = lo, hi
        a, b = group_points(body, q_lo), group_points(body, q_hi)
        if len(a) < 4:
            raise ConfigError(f"{p}: finger {name!r} has no collision geometry")
        move = b.mean(0) - a.mean(0)
        travel = float(np.linalg.norm(move))
        if travel < 1e-6:
            raise ConfigError(f"{p}: zero opening: finger joint {name!r} has range [{lo:g}, {hi:g}] and does not move")
        direction = move / travel
        if abs(direction[0]) < np.cos(np.deg2rad(2.0)):
            raise ConfigError(f"{p}: inconsistent axes: finger joint {name!r} moves along {direction.round(3).tolist()} "
                              "in the grasp frame, not along frame.closing (x)")
        # Closed = the end of the range nearer the hand's centre line.
        closed, opened = (a, b) if abs(a.mean(0)[0]) < abs(b.mean(0)[0]) else (b, a)
        fingers.append({"name": name, "closed": closed, "open": opened, "travel": travel,
                        "side": float(np.sign(opened.mean(0)[0] - closed.mean(0)[0])),
                        "mass": float(sum(model.body_mass[g] for g in _group(model, body)))})
    if fingers[0]["side"] == fingers[1]["side"]:
        raise ConfigError(f"{p}: inconsistent axes: both finger joints open towards the same side (x "
                          f"{'+' if fingers[0]['side'] > 0 else '-'}); they must open away from each other")
    if abs(fingers[0]["travel"] - fingers[1]["travel"]) > 1e-4:
        raise ConfigError(f"{p}: the finger joints' travels differ ({fingers[0]['travel']:.4f} and "
                          f"{fingers[1]['travel']:.4f} m): the fingers of one drive move together")
    left, right = sorted(fingers, key=lambda f: -f["side"])
    travel = 0.5 * (left["travel"] + right["travel"])
    hand = _hull(group_points(palm, q0), f"palm {palm_name!r}", p)
    left_closed = _hull(left["closed"], f"finger {left['name']!r}", p)
    right_closed = _hull(right["closed"], f"finger {right['name']!r}", p)
    gap = float(left_closed[:, 0].min() - right_closed[:, 0].max())
    if gap + 2 * travel <= 1e-4 and gap >= -5e-4:
        raise ConfigError(f"{p}: zero opening: the fingers open to {1000 * (gap + 2 * travel):.2f} mm")
    return _assemble(doc, p, model, palm, hand, left_closed, right_closed, model_path, max_finger=travel, dz=0.0,
                     finger_mass=0.5 * (left["mass"] + right["mass"]))


def _assemble(doc: dict, p: Path, model, palm: int, hand: np.ndarray, left_shut: np.ndarray, right_shut: np.ndarray,
              model_path: Path, *, max_finger: float, dz: float, finger_mass: float, **linkage) -> GripperSpec:
    """The spec from the hulls (grasp frame, fingers shut): the gap, the finger frames, the heights
    (moved by ``dz`` along z: a linkage's are at half opening), the masses and the drive."""
    gap = float(left_shut[:, 0].min() - right_shut[:, 0].max())
    if gap < -5e-4:
        raise ConfigError(f"{p}: the fingers overlap by {-gap * 1000:.1f} mm when shut: check the joint ranges")
    # Finger bodies: origin on the approach axis at the height of the fingers' lowest point.
    jz = float(min(left_shut[:, 2].min(), right_shut[:, 2].min()))
    origin = np.array([0.0, 0.0, jz])
    inner = pad_vertices(left_shut)
    pad_lo, pad_hi = float(inner[:, 2].min() + dz), float(inner[:, 2].max() + dz)
    tcp = doc.get("tcp_z")
    tcp_z = 0.5 * (pad_lo + pad_hi) if tcp is None else _number(tcp, "tcp_z", p)
    fingertip = float(max(left_shut[:, 2].max(), right_shut[:, 2].max()) + dz)
    palm_z = _top_at_centre(hand)
    if not palm_z < tcp_z <= fingertip + 1e-9:
        raise ConfigError(f"{p}: the pad centre (z {tcp_z:.4f} m) must lie between the palm top ({palm_z:.4f}) "
                          f"and the fingertips ({fingertip:.4f}): check frame.approach")
    geo = HandGeometry(hand, left_shut - origin, right_shut - origin, _faces(hand), _faces(left_shut), _faces(right_shut))
    return GripperSpec(
        name=str(doc["name"]),
        acronym_type=str(doc.get("type", doc["name"])),
        geometry=geo,
        finger_joint_z=jz,
        max_finger=max_finger,
        closed_gap=max(gap, 0.0),
        palm_z=palm_z,
        pad_z_min=pad_lo,
        pad_z_max=pad_hi,
        tcp_z=float(tcp_z),
        fingertip_z=fingertip,
        hand_mass=_number(doc.get("hand_mass", float(sum(model.body_mass[b] for b in _group(model, palm)))), "hand_mass", p),
        finger_mass=_number(doc.get("finger_mass", finger_mass), "finger_mass", p),
        grasp_force=_number(doc["grasp_force"], "grasp_force", p),
        close_speed=_number(doc["close_speed"], "close_speed", p),
        description=str(doc.get("description", "")),
        source=str(model_path.name),
        sources={str(k): str(v) for k, v in (doc.get("sources") or {}).items()},
        **linkage,
    )


def _number(v, field: str, p: Path) -> float:
    if isinstance(v, bool):
        raise ConfigError(f"{p}: field {field!r} must be a number, got {v!r}")
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"{p}: field {field!r} must be a number, got {v!r}") from None
    if not np.isfinite(x) or x <= 0:
        raise ConfigError(f"{p}: field {field!r} must be positive, got {v!r}")
    return x


def _descendants(model, body: int) -> set[int]:
    out = {body}
    for b in range(1, model.nbody):
        c = b
        while c not in out and c != 0:
            c = int(model.body_parentid[c])
        if c in out:
            out.add(b)
    return out


def _linkage_spec(model, data, doc, joints, palm, palm_name, T_G_w, in_G, group_points, p, model_path) -> GripperSpec:
    """A parallel-linkage gripper: each ``fingers`` joint turns a crank (knuckle), each ``pads``
    joint carries a pad link that counter-rotates so that the pad keeps its orientation."""
    import mujoco

    pads = doc.get("pads")
    if not (isinstance(pads, list) and len(pads) == 2 and all(isinstance(x, str) for x in pads)):
        raise ConfigError(f"{p}: field 'pads' must list the two pad links' joints, got {pads!r}")
    q0 = model.qpos0.copy()
    R_G_w = T_G_w[:3, :3]
    sides = []
    for crank_j, pad_name in zip(joints, pads):
        cname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, crank_j)
        pj = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, pad_name)
        if pj < 0:
            raise ConfigError(f"{p}: field 'pads': no joint {pad_name!r} in {model_path.name}")
        if model.jnt_type[pj] != mujoco.mjtJoint.mjJNT_HINGE:
            raise ConfigError(f"{p}: pad joint {pad_name!r} must be revolute (it keeps the pad parallel)")
        crank_body, pad_body = int(model.jnt_bodyid[crank_j]), int(model.jnt_bodyid[pj])
        if int(model.body_parentid[crank_body]) not in _group(model, palm):
            raise ConfigError(f"{p}: finger joint {cname!r} must turn a link fixed to the palm")
        if pad_body not in _descendants(model, crank_body) or pad_body == crank_body:
            raise ConfigError(f"{p}: pad joint {pad_name!r} must move a link carried by the crank of {cname!r}")
        data.qpos[:] = q0
        mujoco.mj_kinematics(model, data)
        axis_c = R_G_w @ data.xaxis[crank_j]
        axis_p = R_G_w @ data.xaxis[pj]
        if abs(axis_c[1]) < np.cos(np.deg2rad(2.0)):
            raise ConfigError(f"{p}: inconsistent axes: crank joint {cname!r} turns about {axis_c.round(3).tolist()} "
                              "in the grasp frame, not about y (perpendicular to frame.approach and frame.closing)")
        dot = float(axis_c @ axis_p)
        if abs(dot) < np.cos(np.deg2rad(2.0)):
            raise ConfigError(f"{p}: pad joint {pad_name!r} is not parallel to crank {cname!r}: not a parallel linkage")
        sgn = np.sign(dot)
        ac, ap = model.jnt_qposadr[crank_j], model.jnt_qposadr[pj]
        if not model.jnt_limited[crank_j] or model.jnt_range[crank_j][1] - model.jnt_range[crank_j][0] <= 1e-6:
            raise ConfigError(f"{p}: zero opening: crank joint {cname!r} has no range")

        def config(v, ac=ac, ap=ap, sgn=sgn):
            q = q0.copy()
            q[ac] = v
            q[ap] = q0[ap] - sgn * (v - q0[ac])  # counter-rotation: the pad link keeps its orientation
            return q

        lo, hi = (float(v) for v in model.jnt_range[crank_j])
        a, b = group_points(pad_body, config(lo)), group_points(pad_body, config(hi))
        if len(a) < 4:
            raise ConfigError(f"{p}: pad link of {pad_name!r} has no collision geometry")
        if not np.allclose(a - a.mean(0), b - b.mean(0), atol=1e-5):
            raise ConfigError(f"{p}: the pad link of {pad_name!r} turns while {cname!r} moves: not a parallel linkage")
        v_shut, v_open = (lo, hi) if abs(a.mean(0)[0]) < abs(b.mean(0)[0]) else (hi, lo)
        shut, opened = (a, b) if v_shut == lo else (b, a)
        data.qpos[:] = config(v_shut)
        mujoco.mj_kinematics(model, data)
        P = in_G(data.xanchor[crank_j][None])[0]
        Q = in_G(data.xanchor[pj][None])[0]
        knuckle = group_points(crank_body, config(v_shut))
        c = Q - P
        side = float(np.sign(opened.mean(0)[0] - shut.mean(0)[0]))
        sides.append({"name": cname, "pad": pad_name, "P": P, "c": c, "side": side, "shut": shut, "open_mean": opened.mean(0),
                      "range": abs(hi - lo), "knuckle": knuckle - P if len(knuckle) >= 4 else None,
                      "finger_mass": float(sum(model.body_mass[g] for g in _descendants(model, pad_body))),
                      "knuckle_mass": float(sum(model.body_mass[g] for g in _group(model, crank_body)))})
    if sides[0]["side"] == sides[1]["side"]:
        raise ConfigError(f"{p}: inconsistent axes: both cranks open towards the same side")
    left, right = sorted(sides, key=lambda f: -f["side"])
    # Left crank: angle from +z towards +x; the right one must be its mirror image (x -> -x).
    crank = float(np.hypot(left["c"][0], left["c"][2]))
    a0 = float(np.arctan2(left["c"][0], left["c"][2]))
    a0r = float(np.arctan2(-right["c"][0], right["c"][2]))
    mirror = (abs(left["P"][0] + right["P"][0]) < 1e-3 and abs(left["P"][2] - right["P"][2]) < 1e-3
              and abs(crank - float(np.hypot(right["c"][0], right["c"][2]))) < 1e-4 and abs(a0 - a0r) < 1e-3
              and abs(left["range"] - right["range"]) < 1e-3 and abs(left["c"][1]) < 1e-3 and abs(right["c"][1]) < 1e-3)
    if not mirror:
        raise ConfigError(f"{p}: the two fingers' linkages are not mirror images about the approach axis "
                          "(pivots, crank lengths, angles and ranges must match)")
    qmax = 0.5 * (left["range"] + right["range"])
    # The engines build a crank whose tip turns from +z towards +x (left) as it opens, with the
    # opening growing over the whole range: check that the model's linkage is that one.
    if not (np.cos(a0) > 0 and np.cos(a0 + qmax) > 0):
        raise ConfigError(f"{p}: the cranks must point towards the fingertips (angle from the approach axis within ±90° "
                          f"over the whole range; here {np.degrees(a0):.0f}° shut to {np.degrees(a0 + qmax):.0f}° open)")
    predicted = crank * np.array([np.sin(a0 + qmax) - np.sin(a0), 0.0, np.cos(a0 + qmax) - np.cos(a0)])
    actual = left["open_mean"] - left["shut"].mean(0)
    if not np.allclose(predicted, actual, atol=2e-4):
        raise ConfigError(f"{p}: the left pad moves by {np.round(actual * 1000, 1).tolist()} mm from shut to open, not along "
                          f"the arc of its crank ({np.round(predicted * 1000, 1).tolist()} mm): not a parallel linkage the engines model")
    hand = _hull(group_points(palm, q0), f"palm {palm_name!r}", p)
    left_shut = _hull(left["shut"], f"pad link of {left['pad']!r}", p)
    right_shut = _hull(right["shut"], f"pad link of {right['pad']!r}", p)
    kl = _hull(left["knuckle"], "left crank", p) if left["knuckle"] is not None else None
    kr = _hull(right["knuckle"], "right crank", p) if right["knuckle"] is not None else None
    # Heights at half opening (the pads move along z on their arc): docs/grippers.md.
    dz = crank * (np.cos(a0 + 0.5 * qmax) - np.cos(a0))
    return _assemble(
        doc, p, model, palm, hand, left_shut, right_shut, model_path, max_finger=qmax, dz=dz,
        finger_mass=0.5 * (left["finger_mass"] + right["finger_mass"]),
        kinematics="parallel-linkage", crank=crank, pivot_x=float(0.5 * (left["P"][0] - right["P"][0])),
        pivot_z=float(0.5 * (left["P"][2] + right["P"][2])), crank_angle=a0, knuckle_left=kl, knuckle_right=kr,
        knuckle_mass=_number(doc.get("knuckle_mass", max(0.5 * (left["knuckle_mass"] + right["knuckle_mass"]), 1e-3)),
                             "knuckle_mass", p),
    )
