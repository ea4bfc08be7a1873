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


def write_object_folder(folder: Path, g: GraspSet) -> None:
    """DexGraspBench's object folder: the mesh (``mesh/simplified.obj``), its convex pieces
    (``urdf/meshes/convex_piece_XXX.obj``, qdgset's own decomposition) and ``info/simplified.json``."""
    import trimesh

    from qdgset.objects.prepare import prepare_object  # lazy: the decomposition, only for this export

    obj = prepare_object(g.mesh_path(), mass=g.obj.mass, friction=g.obj.friction)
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


def grasp_dicts(g: GraspSet, hand, obj_path: str) -> list[dict[str, Any]]:
    """One DexGraspBench dict per grasp of ``g`` (searched with ``hand``)."""
    if tuple(g.hand["joint_names"]) != tuple(hand.joints):
        raise DatasetError(f"{g.path}: the file's joints differ from hand {hand.name}'s YAML (it changed since the search)")
    T_W_palm = palm_in_mjcf(hand.model_path, hand.palm)
    T_G_W = hand.T_G_palm @ np.linalg.inv(T_W_palm)
    out = []
    for i in range(len(g)):
        root = _root(g.transforms[i] @ T_G_W)
        d: dict[str, Any] = {"obj_path": obj_path, "obj_scale": 1.0,
                             "obj_pose": np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])}
        for key in ("pregrasp_qpos", "grasp_qpos", "squeeze_qpos"):
            d[key] = np.concatenate([root, hand.qpos(g.hand[key][i])])
        out.append(d)
    return out


def export_hand_file(g: GraspSet, out: Path, name: str, final_out: Path | None = None) -> dict[str, Any]:
    """Write ``g``'s object folder and grasps under ``out`` (``object/<name>/``,
    ``graspdata/<name>/scale100_pose000/<i>.npy``); ``final_out`` is where ``out`` will end up (the
    absolute ``obj_path``). Returns the index entry."""
    hand = hand_from_file(g)
    folder = out / "object" / name
    obj_path = str(((final_out or out) / "object" / name).resolve())
    dicts = grasp_dicts(g, hand, obj_path)
    write_object_folder(folder, g)
    gd = out / "graspdata" / name / SCALE_POSE
    gd.mkdir(parents=True, exist_ok=True)
    for i, d in enumerate(dicts):
        with open(gd / f"{i}.npy", "wb") as f:
            np.save(f, d, allow_pickle=True)  # DexGraspBench's format: a pickled dict
    return {"name": name, "hand": hand.name, "grasps": len(dicts), "object": f"object/{name}",
            "graspdata": f"graspdata/{name}/{SCALE_POSE}", "robust": int(g.robust.sum())}


__all__ = ["export_hand_file", "grasp_dicts", "hand_from_file", "palm_in_mjcf", "write_object_folder", "SCALE_POSE"]
