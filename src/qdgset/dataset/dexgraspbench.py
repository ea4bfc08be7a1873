"""Export a hand's grasp file for DexGraspBench (JYChen18/DexGraspBench, MuJoCo; docs/file-format.md,
"DexGraspBench").

What its evaluation reads, per grasp, is one pickled dict ``graspdata/<object>/<scale_pose>/<i>.npy``
(``np.load(path, allow_pickle=True).item()``) with

- ``obj_path``: the object's folder (absolute here): ``info/simplified.json`` (``mass``, ``density``,
  ``scale``, ``gravity_center``, ``obb``) and ``urdf/meshes/convex_piece_XXX.obj`` (the convex
  pieces it simulates; ``mesh/simplified.obj`` for viewing);
- ``obj_scale`` (1.0: meshes in metres) and ``obj_pose`` (7: xyz + quaternion wxyz; the object at
  the world origin in its mesh frame);
- ``pregrasp_qpos``, ``grasp_qpos``, ``squeeze_qpos``: the hand root's pose (xyz + quaternion
  wxyz: the hand MJCF's world frame in the object frame) then every joint of the hand model in
  the MJCF's order (mimic joints following their leaders).

Frames: qdgset's ``T_object_G`` (the grasp frame ``G``), the YAML's ``T_palm_G`` and the palm body's
pose ``T_W_palm`` in the MJCF give ``T_object_W = T_object_G · T_G_palm · T_W_palm⁻¹``.
These files need ``allow_pickle`` to read: qdgset writes them and never loads them.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.atomic import write_bytes_atomic, write_text_atomic
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.graspfile import GraspSet

#: DexGraspBench's folder of one (scale, pose) of an object: scale × 100 in three digits.
SCALE_POSE = "scale100_pose000"


def _quat_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _mat_quat(R: np.ndarray) -> np.ndarray:
    """Quaternion wxyz (w ≥ 0) of a rotation matrix."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    q = np.array([w, x, y, z])
    return q if q[0] >= 0 else -q


def palm_in_mjcf(model_path: Path, palm: str) -> np.ndarray:
    """``T_W_palm`` (4,4): the palm body's pose in the MJCF's world frame, from the ``pos`` and
    ``quat`` of the palm and its ancestors (DatasetError for a URDF or another orientation attribute)."""
    if model_path.suffix.lower() != ".xml":
        raise DatasetError(f"{model_path}: DexGraspBench simulates MJCF hands; this hand's model is not one")
    root = ET.parse(model_path).getroot()
    parent = {c: p for p in root.iter() for c in p}
    body = next((b for b in root.iter("body") if b.get("name") == palm), None)
    if body is None:
        raise DatasetError(f"{model_path}: no body {palm!r}")
    T = np.eye(4)
    while body is not None and body.tag == "body":
        if any(body.get(k) for k in ("euler", "axisangle", "xyaxes", "zaxis")):
            raise DatasetError(f"{model_path}: body {body.get('name')!r} is oriented by other than quat")
        A = np.eye(4)
        A[:3, :3] = _quat_mat([float(v) for v in (body.get("quat") or "1 0 0 0").split()])
        A[:3, 3] = [float(v) for v in (body.get("pos") or "0 0 0").split()]
        T = A @ T
        body = parent.get(body)
    return T


def _root(T: np.ndarray) -> np.ndarray:
    return np.concatenate([T[:3, 3], _mat_quat(T[:3, :3])])


def hand_from_file(g: GraspSet):
    """The :class:`~qdgset.grippers.hand.HandSpec` a hand's grasp file was searched with (its YAML, as
    ``run/gripper_json`` records it); DatasetError for a parallel-jaw file or a YAML not found."""
    from qdgset.grippers.hand import load_hand  # lazy: the hand loader brings MuJoCo, only for this export

    if g.hand is None:
        raise DatasetError(f"{g.path}: a parallel-jaw grasp file (gripper {g.gripper_type!r}): DexGraspBench "
                           "takes multi-finger hand grasps only (search with --gripper HAND.yaml)")
    try:
        path = json.loads(g.run["gripper_json"])["path"]
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{g.path}: run/gripper_json does not name the hand's YAML ({exc})") from None
    if not Path(path).is_file():
        raise DatasetError(f"{g.path}: the hand YAML {path} recorded in run/gripper_json is not here")
    return load_hand(path)


def _prepared(g: GraspSet):
    """``g``'s object prepared as its search prepared it (mesh, convex pieces, mass, friction)."""
    from qdgset.objects.prepare import prepare_object  # lazy: the decomposition, only for this export

    return prepare_object(g.mesh_path(), mass=g.obj.mass, friction=g.obj.friction)


def write_object_folder(folder: Path, g: GraspSet, obj=None) -> None:
    """DexGraspBench's object folder: the mesh (``mesh/simplified.obj``), its convex pieces
    (``urdf/meshes/convex_piece_XXX.obj``, qdgset's own decomposition) and ``info/simplified.json``;
    ``obj``: ``g``'s object already prepared (default: prepared here)."""
    import trimesh

    obj = _prepared(g) if obj is None else obj
    mesh = obj.mesh
    write_bytes_atomic(_mk(folder / "mesh/simplified.obj"), mesh.export(file_type="obj").encode(), fsync=False)
    for k, part in enumerate(obj.parts):
        hull = trimesh.Trimesh(np.asarray(part, float)).convex_hull
        write_bytes_atomic(_mk(folder / f"urdf/meshes/convex_piece_{k:03d}.obj"), hull.export(file_type="obj").encode(),
                           fsync=False)
    info = {"gravity_center": np.asarray(obj.com, float).tolist(), "obb": np.asarray(mesh.extents, float).tolist(),
            "scale": 1.0, "density": float(obj.mass / max(mesh.volume, 1e-12)), "mass": float(obj.mass)}
    write_text_atomic(_mk(folder / "info/simplified.json"), json.dumps(info, indent=1), fsync=False)


def _mk(p: Path) -> Path:
    p.parent.mkdir(parents=True, exist_ok=True)
    return p


#: How far (rad, m for a slide) the settled pre-grasp opens and the settled squeeze closes each
#: synergy joint from where it came to rest (see :func:`settled_grasps`).
SETTLE_DELTA = 0.05


def settled_grasps(transforms: np.ndarray, block: dict, ranges: np.ndarray, delta: float = SETTLE_DELTA
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(T_object_G (N,4,4), pre-grasp, grasp, squeeze (N,J), settled (N,) bool) of a hand's grasps
    as a benchmark that starts from a static object wants them (docs/file-format.md, "DexGraspBench").

    Where the file records where the object came to rest in the closed hand
    (``rest_transforms``) and where the joints did (``grasp_qpos``): the hand at that relative pose,
    ``grasp`` = the resting joints, ``pre-grasp`` / ``squeeze`` = each joint the synergy moves opened /
    closed by ``delta`` from there (clipped to ``ranges`` (J,2)): the fingers touch the object and
    press a little. Elsewhere (older files, grasps never simulated): the file's own values, the open
    hand around the object where it stood before closing and the synergy's full closing."""
    T = np.asarray(transforms, float).copy()
    pre, grasp, squeeze = (np.asarray(block[k], float).copy() for k in ("pregrasp_qpos", "grasp_qpos", "squeeze_qpos"))
    rest = block.get("rest_transforms")
    ok = np.all(np.isfinite(grasp), axis=1)
    if rest is not None:
        rest = np.asarray(rest, float)
        ok &= np.all(np.isfinite(rest), axis=(1, 2))
    else:
        ok[:] = False
    grasp = np.where(np.isfinite(grasp), grasp, pre)
    if ok.any():
        direction = np.sign(squeeze[ok] - pre[ok])
        r = np.asarray(ranges, float)
        lo, hi = np.nan_to_num(r[:, 0], nan=-np.inf), np.nan_to_num(r[:, 1], nan=np.inf)  # NaN: an unlimited joint
        T[ok] = rest[ok]
        pre[ok] = np.clip(grasp[ok] - delta * direction, lo, hi)
        squeeze[ok] = np.clip(grasp[ok] + delta * direction, lo, hi)
    return T, pre, grasp, squeeze, ok


def settle(g, hand, obj, rows: np.ndarray) -> tuple[dict, int]:
    """The hand block of ``g``'s ``rows`` with ``rest_transforms``: the file's where it has them, else
    from its nominal trials run again (deterministic: the search's own closing of the same pose,
    synergy and spread; the number of rows whose resting joints then differ from the file's is
    returned with it, 0 when the file is reproduced)."""
    from qdgset.sim.engines import make_engine, recorded_protocol  # lazy: the simulator, only for files without rest poses

    block = {k: (v[rows] if isinstance(v, np.ndarray) else v) for k, v in g.hand.items()}
    if "rest_transforms" in block or not len(rows):
        return block, 0
    ev = make_engine(obj, hand, recorded_protocol(g.run["protocol"], g.run.get("protocol_settings")))
    poses = g.transforms[rows]
    ev.assign_recorded(poses, block)
    ev.evaluate(poses, dr_trials=0)
    again = ev.joint_record(poses)
    differ = int(np.sum(~np.all(np.isclose(again["grasp_qpos"], block["grasp_qpos"], atol=1e-9, equal_nan=True), axis=1)))
    return {**block, "grasp_qpos": again["grasp_qpos"], "rest_transforms": again["rest_transforms"]}, differ


def _spread_rows(g: GraspSet, ok: np.ndarray, sub: dict) -> dict:
    """A hand block for every row of ``g`` from :func:`settle`'s block of its rows ``ok`` (NaN elsewhere)."""
    out = dict(g.hand)
    rest = np.full((len(g), 4, 4), np.nan)
    rest[ok] = sub["rest_transforms"]
    grasp = np.asarray(g.hand["grasp_qpos"], float).copy()
    grasp[ok] = sub["grasp_qpos"]
    out.update(rest_transforms=rest, grasp_qpos=grasp)
    return out


def grasp_dicts(g: GraspSet, hand, obj_path: str, obj=None) -> list[dict[str, Any]]:
    """One DexGraspBench dict per grasp of ``g`` (searched with ``hand``), settled where the file
    allows it (:func:`settled_grasps`; each dict's ``settled`` says which); ``obj``: ``g``'s object
    already prepared, for a file whose closings must run again (default: prepared here then)."""
    if tuple(g.hand["joint_names"]) != tuple(hand.joints):
        raise DatasetError(f"{g.path}: the file's joints differ from hand {hand.name}'s YAML (it changed since the search)")
    T_W_palm = palm_in_mjcf(hand.model_path, hand.palm)
    T_G_W = hand.T_G_palm @ np.linalg.inv(T_W_palm)
    block = g.hand
    if "rest_transforms" not in block and len(g):  # a file written before they were recorded: its closings run again
        ok = np.flatnonzero(np.all(np.isfinite(np.asarray(g.hand["grasp_qpos"], float)), axis=1))
        block = _spread_rows(g, ok, settle(g, hand, _prepared(g) if obj is None else obj, ok)[0])
    T, pre, grasp, squeeze, settled = settled_grasps(g.transforms, block, hand.ranges)
    out = []
    for i in range(len(g)):
        root = _root(T[i] @ T_G_W)
        d: dict[str, Any] = {"obj_path": obj_path, "obj_scale": 1.0,
                             "obj_pose": np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]), "settled": bool(settled[i])}
        for key, q in (("pregrasp_qpos", pre), ("grasp_qpos", grasp), ("squeeze_qpos", squeeze)):
            d[key] = np.concatenate([root, hand.qpos(q[i])])
        out.append(d)
    return out


def export_hand_file(g: GraspSet, out: Path, name: str, final_out: Path | None = None) -> dict[str, Any]:
    """Write ``g``'s object folder and grasps under ``out`` (``object/<name>/``,
    ``graspdata/<name>/scale100_pose000/<i>.npy``); ``final_out`` is where ``out`` will end up (the
    absolute ``obj_path``). Returns the index entry."""
    hand = hand_from_file(g)
    folder = out / "object" / name
    obj_path = str(((final_out or out) / "object" / name).resolve())
    obj = _prepared(g)  # once, for the object folder and any closing run again
    dicts = grasp_dicts(g, hand, obj_path, obj)
    write_object_folder(folder, g, obj)
    gd = out / "graspdata" / name / SCALE_POSE
    gd.mkdir(parents=True, exist_ok=True)
    for i, d in enumerate(dicts):
        with open(gd / f"{i}.npy", "wb") as f:
            np.save(f, d, allow_pickle=True)  # DexGraspBench's format: a pickled dict
    return {"name": name, "hand": hand.name, "grasps": len(dicts), "object": f"object/{name}",
            "graspdata": f"graspdata/{name}/{SCALE_POSE}", "robust": int(g.robust.sum())}


__all__ = ["export_hand_file", "grasp_dicts", "hand_from_file", "palm_in_mjcf", "settle", "settled_grasps", "write_object_folder",
           "SCALE_POSE", "SETTLE_DELTA"]
