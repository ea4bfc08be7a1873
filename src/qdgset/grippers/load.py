"""Grippers by name or from a spec file: a small YAML that names a URDF or MJCF model's palm, finger
joints and grasp frame (docs/grippers.md, "A spec file").

The model is a URDF, an MJCF, or a xacro file compiled to URDF first (:mod:`qdgset.grippers.ros`,
with the spec's ``args`` and ``packages``). MuJoCo compiles it, so joint axes, ranges, link
placements, rotated joint frames and mesh scales are read the way a simulator reads them. Only
collision geometry is read: a URDF's ``<visual>`` elements are dropped before anything is loaded, so
visual meshes (DAE in most ROS packages) are never needed. URDF collision mesh files may be
relative, absolute, ``file://``, ``package://PKG/...`` (the spec's package folders first) or
``package://pybullet_data/...`` (pip's pybullet_data); any format trimesh reads is accepted
(converted to STL for MuJoCo). Each rigid group (the palm link and everything fixed to it; each
finger link and everything fixed to it) becomes one convex hull.

Fingers are two prismatic joints moving along the grasp frame's closing axis with equal travel (the
engines move them symmetrically, as one drive does), or the two cranks of a parallel linkage
(revolute finger joints whose pad links are named in the spec's ``pads``, docs/grippers.md). Other
linkages are refused with the joint, the quantity and the two values that differ.

A mimic joint (a URDF ``<mimic>``, an MJCF joint equality; MuJoCo compiles both to a joint equality)
follows another joint by a multiplier and an offset: its range is the image of the range of the
joint it follows, whatever its own limits say. The spec's ``limits`` replaces a finger joint's range.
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
from qdgset.grippers.ros import compile_xacro, is_xacro, package_folders, package_root, resolve_package_url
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
                           "knuckle_mass", "args", "packages", "limits", "notes"}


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
    packages = package_folders(doc.get("packages"), p)
    if doc["model"].startswith("package://"):
        model_path = resolve_package_url(doc["model"], packages, f"{p}: field 'model'").resolve()
    else:
        model_path = (p.parent / os.path.expanduser(doc["model"])).resolve()
    if not model_path.is_file():
        raise ConfigError(f"{p}: field 'model': {model_path} not found")
    own = package_root(model_path)
    if own is not None and own[0] not in packages:
        packages[own[0]] = own[1]  # the package that holds the model, found from its package.xml
    if "args" in doc and not is_xacro(model_path):
        raise ConfigError(f"{p}: field 'args' gives xacro arguments, but the model {model_path.name} is not a .xacro file")
    doc = dict(doc, limits=_limits(doc.get("limits"), p), notes=_notes(doc.get("notes"), p))
    frame = doc.get("frame") or {}
    if not isinstance(frame, dict):
        raise ConfigError(f"{p}: field 'frame' must be a mapping with origin, approach and closing")
    bad = sorted(set(frame) - {"origin", "approach", "closing"})
    if bad:
        raise ConfigError(f"{p}: unknown field 'frame.{bad[0]}' (known: origin, approach, closing)")
    T_palm_G = _grasp_frame(frame, p)
    model = _compile(model_path, packages, doc.get("args"), p)
    return _spec_from_model(model, doc, T_palm_G, p, model_path)


def _limits(v, p: Path) -> dict[str, tuple[float, float]]:
    """The spec's ``limits``: finger joint name → (lower, upper) in rad or m, replacing the model's."""
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise ConfigError(f"{p}: field 'limits' must map finger joint names to [lower, upper], got {v!r}")
    out = {}
    for name, lim in v.items():
        ok = isinstance(lim, list) and len(lim) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                             and np.isfinite(x) for x in lim)
        if not (isinstance(name, str) and ok and lim[0] < lim[1]):
            raise ConfigError(f"{p}: field 'limits': {name!r} must be [lower, upper] with lower < upper, got {lim!r}")
        out[name] = (float(lim[0]), float(lim[1]))
    return out


def _notes(v, p: Path) -> tuple[str, ...]:
    """The spec's ``notes``: what the model leaves out, printed by ``gripper check`` (a string or a list)."""
    if v is None:
        return ()
    v = [v] if isinstance(v, str) else v
    if not (isinstance(v, list) and all(isinstance(x, str) and x.strip() for x in v)):
        raise ConfigError(f"{p}: field 'notes' must be a string or a list of strings, got {v!r}")
    return tuple(" ".join(x.split()) for x in v)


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


def _urdf_with_assets(root: ET.Element, path: Path, packages: dict[str, Path]) -> tuple[str, dict[str, bytes]]:
    """The URDF's text, collision geometry only, with every mesh replaced by an STL asset MuJoCo can
    read, and those assets. ``path``: the file the URDF came from (relative mesh paths start there)."""
    import trimesh

    if root.tag != "robot":
        raise ConfigError(f"{path}: not a URDF (root element <{root.tag}>, expected <robot>)")
    # Visual geometry is never needed for simulation (DAE in most ROS packages): dropped unread.
    for link in root.iter("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
    assets: dict[str, bytes] = {}
    for k, mesh in enumerate(root.iter("mesh")):
        fn = mesh.get("filename") or ""
        pkg = fn[len("package://"):].partition("/")[0] if fn.startswith("package://") else None
        if pkg is not None and pkg in packages:
            f = resolve_package_url(fn, packages, str(path))
        elif fn.startswith("package://pybullet_data/"):
            import pybullet_data

            f = Path(pybullet_data.getDataPath()) / fn[len("package://pybullet_data/"):]
            if not f.is_file():
                raise MeshError(f"{path}: mesh {fn!r} not found in pybullet_data")
        elif pkg is not None:  # a package the spec does not map: the URDF's folders, $ROS_PACKAGE_PATH
            try:
                f = resolve_urdf_path(fn, path)
            except MeshError:
                resolve_package_url(fn, packages, f"{path}: mesh")  # raises, naming the package
        else:
            f = resolve_urdf_path(fn, path)
        m = read_mesh_file(f)
        buf = io.BytesIO()
        trimesh.exchange.export.export_mesh(m, buf, file_type="stl")
        name = f"mesh{k}.stl"
        assets[name] = buf.getvalue()
        mesh.set("filename", name)
    # Keep every link a body (fixed children are grouped below) and read collision geometry only;
    # a model's own <mujoco> element keeps its other settings.
    ext = root.find("mujoco")
    if ext is None:
        ext = ET.SubElement(root, "mujoco")
    compiler = ext.find("compiler")
    if compiler is None:
        compiler = ET.SubElement(ext, "compiler")
    compiler.attrib.update({"fusestatic": "false", "discardvisual": "true", "strippath": "true"})
    return ET.tostring(root, encoding="unicode"), assets


def _compile(path: Path, packages: dict[str, Path], args, p: Path):
    """The MuJoCo model of a URDF, MJCF or xacro file (xacro compiled to URDF first)."""
    import mujoco

    try:
        if is_xacro(path):
            text = compile_xacro(path, args, packages, p)
            try:
                root = ET.fromstring(text)
            except ET.ParseError as exc:
                raise ConfigError(f"{path}: xacro gave XML that does not parse ({exc})") from exc
            return mujoco.MjModel.from_xml_string(*_urdf_with_assets(root, path, packages))
        if path.suffix.lower() == ".urdf":
            try:
                root = ET.parse(path).getroot()
            except ET.ParseError as exc:
                raise ConfigError(f"{path}: not valid XML ({exc})") from exc
            return mujoco.MjModel.from_xml_string(*_urdf_with_assets(root, path, packages))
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
        joints.append(j)
    mimics = _mimics(model)
    ranges, reading = _finger_ranges(model, joints, mimics, doc["limits"], p)
    doc = dict(doc, notes=tuple(doc["notes"]) + tuple(reading))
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
        return _linkage_spec(model, data, doc, joints, palm, palm_name, T_G_w, in_G, group_points, p, model_path,
                             ranges, mimics)
    if len(kinds) > 1:
        raise ConfigError(f"{p}: inconsistent axes: one finger joint is prismatic and the other revolute")
    if doc.get("pads"):
        raise ConfigError(f"{p}: field 'pads' is for parallel-linkage grippers (revolute finger joints) only")
    fingers = []
    for j, name in zip(joints, doc["fingers"]):
        body = int(model.jnt_bodyid[j])
        if body in _group(model, palm):
            raise ConfigError(f"{p}: finger joint {name!r} moves the palm link itself")
        lo, hi = ranges[j]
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


def _mimics(model) -> dict[int, tuple[int, float, float]]:
    """Mimic joints: joint id → (the joint it follows, offset, multiplier), from the linear joint
    equalities MuJoCo compiles a URDF's ``<mimic>`` (and an MJCF's ``<equality><joint>``) into:
    ``q − q0 = offset + multiplier · (q_followed − q0_followed)``."""
    import mujoco

    out = {}
    for e in range(model.neq):
        if (model.eq_type[e] != mujoco.mjtEq.mjEQ_JOINT or model.eq_obj2id[e] < 0 or not model.eq_active0[e]
                or np.any(model.eq_data[e][2:5] != 0)):
            continue  # not a joint following another linearly
        out[int(model.eq_obj1id[e])] = (int(model.eq_obj2id[e]), float(model.eq_data[e][0]), float(model.eq_data[e][1]))
    return out


def _jname(model, j: int) -> str:
    import mujoco

    return str(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j))


def _finger_ranges(model, joints: list[int], mimics: dict, limits: dict, p: Path):
    """Each finger joint's (lower, upper) ends: the spec's ``limits``; else, for a mimic joint, the
    image of the range of the joint it follows (its own limits do not bound it); else its own
    limits. Also the notes saying where a range differs from the joint's own limits."""
    names = [_jname(model, j) for j in joints]
    bad = sorted(set(limits) - set(names))
    if bad:
        raise ConfigError(f"{p}: field 'limits': {bad[0]!r} is not a finger joint (fingers: {', '.join(names)})")

    def own(j: int) -> tuple[float, float] | None:
        lo, hi = (float(v) for v in model.jnt_range[j])
        return (lo, hi) if model.jnt_limited[j] and hi > lo else None

    def rng(j: int, seen: frozenset) -> tuple[float, float]:
        name = _jname(model, j)
        if name in limits:
            return limits[name]
        if j in mimics and mimics[j][0] not in seen:
            lead, c0, c1 = mimics[j]
            lo, hi = rng(lead, seen | {j})
            q0, q0_lead = float(model.qpos0[model.jnt_qposadr[j]]), float(model.qpos0[model.jnt_qposadr[lead]])
            a, b = q0 + c0 + c1 * (lo - q0_lead), q0 + c0 + c1 * (hi - q0_lead)
            return (min(a, b), max(a, b))
        r = own(j)
        if r is None:
            raise ConfigError(f"{p}: zero opening: joint {name!r} has no travel (its limits are missing or equal): "
                              "give its range in the model or in the spec's field 'limits'")
        return r

    ranges, notes = {}, []
    for j, name in zip(joints, names):
        ranges[j] = rng(j, frozenset({j}))
        o, (lo, hi) = own(j), ranges[j]
        if name in limits:
            model_says = f"[{o[0]:.4g}, {o[1]:.4g}]" if o else "none"
            notes.append(f"{name}: range [{lo:.4g}, {hi:.4g}] from the spec's limits (the model's: {model_says})")
        elif j in mimics and (o is None or abs(o[0] - lo) > 1e-9 or abs(o[1] - hi) > 1e-9):
            lead, c0, c1 = mimics[j]
            notes.append(f"{name} follows {_jname(model, lead)} (multiplier {c1:g}, offset {c0:g}): its range "
                         f"[{lo:.4g}, {hi:.4g}] is that of {_jname(model, lead)}, not its own limits "
                         + (f"[{o[0]:.4g}, {o[1]:.4g}]" if o else "(none)"))
    return ranges, notes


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
        notes=tuple(doc.get("notes", ())),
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


def _check_pad_mimic(model, mimics: dict, crank_j: int, pj: int, sgn: float, ends: tuple[float, float], p: Path) -> None:
    """A pad joint that mimics the crank (or the joint the crank follows) must turn it back by the
    crank's angle, as a parallel linkage does; refused otherwise, with the angles at the end that differs."""
    if pj not in mimics:
        return
    lead, c0, c1 = mimics[pj]

    def qa(j: int) -> float:  # the joint's reference position
        return float(model.qpos0[model.jnt_qposadr[j]])

    if lead == crank_j:
        k0, k1 = 0.0, 1.0
    elif crank_j in mimics and mimics[crank_j][0] == lead and mimics[crank_j][2] != 0:
        _, k0, k1 = mimics[crank_j]
    else:
        return  # the pad follows a joint not tied to this crank: the pad check below decides
    for v in ends:
        lead_at = qa(lead) + (v - qa(crank_j) - k0) / k1  # the followed joint where the crank is at v
        mimicked = qa(pj) + c0 + c1 * (lead_at - qa(lead))
        parallel = qa(pj) - sgn * (v - qa(crank_j))
        if abs(mimicked - parallel) > 1e-3:
            raise ConfigError(f"{p}: pad joint {_jname(model, pj)!r} follows {_jname(model, lead)!r} (multiplier {c1:g}, "
                              f"offset {c0:g}): with crank {_jname(model, crank_j)!r} at {v:.4g} rad it is at {mimicked:.4g} "
                              f"rad, where a pad that stays parallel is at {parallel:.4g} rad: not a parallel linkage")


def _mirror_difference(left: dict, right: dict, crank: float, a0: float, a0r: float) -> str | None:
    """What keeps the right linkage from being the left one's mirror image (x → −x in the grasp
    frame), naming the joints, the quantity and both values; None where they match."""
    ln, rn = left["name"], right["name"]

    def mm(v: float) -> str:
        return f"{v * 1000:.1f} mm"

    cr = float(np.hypot(right["c"][0], right["c"][2]))
    checks = [
        (abs(left["P"][0] + right["P"][0]) >= 1e-3, "pivot distance from the approach axis (x)",
         mm(left["P"][0]), mm(-right["P"][0])),
        (abs(left["P"][2] - right["P"][2]) >= 1e-3, "pivot height (z)", mm(left["P"][2]), mm(right["P"][2])),
        (abs(crank - cr) >= 1e-4, "crank length (pivot to pad joint)", mm(crank), mm(cr)),
        (abs(a0 - a0r) >= 1e-3, "crank angle from the approach axis when shut",
         f"{np.degrees(a0):.2f}°", f"{np.degrees(a0r):.2f}°"),
        (abs(left["range"] - right["range"]) >= 1e-3, "range",
         f"{left['range']:.4g} rad [{left['ends'][0]:.4g}, {left['ends'][1]:.4g}]",
         f"{right['range']:.4g} rad [{right['ends'][0]:.4g}, {right['ends'][1]:.4g}]"),
        (abs(left["c"][1]) >= 1e-3 or abs(right["c"][1]) >= 1e-3, "crank offset along y (out of the closing plane)",
         mm(left["c"][1]), mm(right["c"][1])),
    ]
    for bad, what, a, b in checks:
        if bad:
            return f"{what}: {a} for {ln!r} (left), {b} for {rn!r} (right)"
    return None


def _linkage_spec(model, data, doc, joints, palm, palm_name, T_G_w, in_G, group_points, p, model_path,
                  ranges, mimics) -> GripperSpec:
    """A parallel-linkage gripper: each ``fingers`` joint turns a crank (knuckle), each ``pads``
    joint carries a pad link that counter-rotates so that the pad keeps its orientation.
    ``ranges``: each crank's (lower, upper) (:func:`_finger_ranges`); ``mimics``: :func:`_mimics`."""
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
            raise ConfigError(f"{p}: pad joint {pad_name!r} is not parallel to crank {cname!r} (their axes, "
                              f"{axis_p.round(3).tolist()} and {axis_c.round(3).tolist()} in the grasp frame, are "
                              f"{np.degrees(np.arccos(min(abs(dot), 1.0))):.1f}° apart): not a parallel linkage")
        sgn = np.sign(dot)
        ac, ap = model.jnt_qposadr[crank_j], model.jnt_qposadr[pj]
        lo, hi = ranges[crank_j]
        if hi - lo <= 1e-6:
            raise ConfigError(f"{p}: zero opening: crank joint {cname!r} has no range ([{lo:g}, {hi:g}])")

        def config(v, ac=ac, ap=ap, sgn=sgn):
            q = q0.copy()
            q[ac] = v
            q[ap] = q0[ap] - sgn * (v - q0[ac])  # counter-rotation: the pad link keeps its orientation
            return q

        _check_pad_mimic(model, mimics, crank_j, pj, sgn, (lo, hi), p)
        a, b = group_points(pad_body, config(lo)), group_points(pad_body, config(hi))
        if len(a) < 4:
            raise ConfigError(f"{p}: pad link of {pad_name!r} has no collision geometry")
        if not np.allclose(a - a.mean(0), b - b.mean(0), atol=1e-5):
            moved = float(np.abs((a - a.mean(0)) - (b - b.mean(0))).max())
            raise ConfigError(f"{p}: the pad link of {pad_name!r} turns while {cname!r} moves from {lo:.4g} to {hi:.4g} rad "
                              f"(its points move by up to {moved * 1000:.2f} mm about its centre): not a parallel linkage")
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
                      "range": abs(hi - lo), "ends": (lo, hi), "knuckle": knuckle - P if len(knuckle) >= 4 else None,
                      "finger_mass": float(sum(model.body_mass[g] for g in _descendants(model, pad_body))),
                      "knuckle_mass": float(sum(model.body_mass[g] for g in _group(model, crank_body)))})
    if sides[0]["side"] == sides[1]["side"]:
        raise ConfigError(f"{p}: inconsistent axes: both cranks open towards the same side")
    left, right = sorted(sides, key=lambda f: -f["side"])
    # Left crank: angle from +z towards +x; the right one must be its mirror image (x -> -x).
    crank = float(np.hypot(left["c"][0], left["c"][2]))
    a0 = float(np.arctan2(left["c"][0], left["c"][2]))
    a0r = float(np.arctan2(-right["c"][0], right["c"][2]))
    differs = _mirror_difference(left, right, crank, a0, a0r)
    if differs:
        raise ConfigError(f"{p}: the two fingers' linkages are not mirror images about the approach axis: {differs}")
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
