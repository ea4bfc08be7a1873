"""A hand's grasp file (docs/file-format.md, "Hands") and its DexGraspBench export: the hand block
round-trips, parallel-jaw files are refused by the export in one line, and ``qdgset search
--gripper HAND.yaml`` writes a file end to end (slow)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from qdgset.dataset.graspfile import GraspSet, ObjectInfo, read_grasp_file, write_grasp_file
from qdgset.dataset.grasps import LABEL_KEYS

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hands_helpers import hand_yaml  # noqa: E402


def _labels(n: int) -> dict:
    out = {k: np.zeros(n, np.int8) for k in LABEL_KEYS}
    out["quality"] = np.full(n, np.nan)
    return out


def _set(n: int = 3, hand: dict | None = None) -> GraspSet:
    return GraspSet(transforms=np.tile(np.eye(4), (n, 1, 1)), labels=_labels(n),
                    obj=ObjectInfo(file="box.stl", scale=1.0, mass=0.1, com=np.zeros(3), density=500.0, friction=1.0),
                    run={"method": "m", "protocol": "qdg-hand@2", "seed": 0, "evaluations_total": 1,
                         "evaluations_valid_first": 1, "elapsed_s": 0.0}, hand=hand)


def test_hand_block_round_trips(tmp_path):
    q = np.arange(6, dtype=float).reshape(3, 2)
    hand = {"synergy": [0, 1, 1], "pregrasp_qpos": q, "grasp_qpos": q + 1, "squeeze_qpos": q + 2,
            "joint_names": ("a", "b"), "synergy_names": ("pinch", "power")}
    trimesh.creation.box().export(tmp_path / "box.stl")
    write_grasp_file(tmp_path / "h.h5", _set(hand=hand))
    g = read_grasp_file(tmp_path / "h.h5")
    np.testing.assert_array_equal(g.hand["synergy"], [0, 1, 1])
    np.testing.assert_array_equal(g.hand["squeeze_qpos"], q + 2)
    assert list(g.hand["joint_names"]) == ["a", "b"] and g.select([2]).hand["grasp_qpos"].tolist() == [[5.0, 6.0]]
    with pytest.raises(ValueError, match="synergy indices"):
        _set(hand={**hand, "synergy": [0, 1, 2]})


def test_parallel_jaw_file_has_no_hand_block():
    assert _set().hand is None


@pytest.mark.slow
def test_search_with_a_hand_and_export_for_dexgraspbench(tmp_path):
    yaml = hand_yaml("allegro_right", tmp_path)
    trimesh.creation.icosphere(radius=0.035, subdivisions=2).export(tmp_path / "ball.stl")
    run = [sys.executable, "-m", "qdgset"]
    out = tmp_path / "g.h5"
    r = subprocess.run(run + ["search", str(tmp_path / "ball.stl"), "--mass", "0.1", "--gripper", str(yaml), "--budget", "40",
                              "--batch", "20", "--quiet", "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    g = read_grasp_file(out)
    assert g.gripper_type == "allegro_right" and g.run["protocol"] == "qdg-hand@2"
    assert g.hand["grasp_qpos"].shape == (len(g), 16) and np.isfinite(g.hand["grasp_qpos"]).all()
    r = subprocess.run(run + ["export", str(out), "--format", "dexgraspbench", "--out", str(tmp_path / "dgb")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    files = sorted((tmp_path / "dgb" / "graspdata").glob("*/scale100_pose000/*.npy"))
    assert len(files) == len(g)
    d = np.load(files[0], allow_pickle=True).item()  # DexGraspBench's format is a pickled dict (test only)
    assert d["pregrasp_qpos"].shape == (7 + 16,) and (Path(d["obj_path"]) / "info/simplified.json").is_file()
    assert list((Path(d["obj_path"]) / "urdf/meshes").glob("convex_piece_*.obj"))
    # a parallel-jaw file: one line, status 2, nothing written
    pj = tmp_path / "pj.h5"
    g2 = read_grasp_file(out)
    g2.hand = None
    write_grasp_file(pj, g2, mesh_path=tmp_path / "ball.stl")
    r = subprocess.run(run + ["export", str(pj), "--format", "dexgraspbench", "--out", str(tmp_path / "no")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "parallel-jaw" in r.stderr and not (tmp_path / "no").exists()


def test_settled_grasps_start_where_the_fingers_came_to_rest():
    """The DexGraspBench export's grasps (dataset.dexgraspbench.settled_grasps): the hand at the
    object's resting pose, the resting joints, pre-grasp and squeeze 0.05 rad either side of them
    along the synergy's closing (clipped to the range); rows without a rest pose as recorded."""
    from qdgset.dataset.dexgraspbench import SETTLE_DELTA, settled_grasps

    T = np.tile(np.eye(4), (2, 1, 1))
    rest = T.copy()
    rest[0, :3, 3] = [0.0, 0.01, 0.02]
    rest[1] = np.nan  # never simulated
    block = {"pregrasp_qpos": np.array([[0.0, 1.0], [0.0, 1.0]]), "grasp_qpos": np.array([[0.5, 1.0], [np.nan, np.nan]]),
             "squeeze_qpos": np.array([[1.0, 1.0], [1.0, 0.0]]), "rest_transforms": rest}
    Ts, pre, grasp, sq, ok = settled_grasps(T, block, np.array([[0.0, 0.52], [0.0, 2.0]]))
    assert ok.tolist() == [True, False]
    np.testing.assert_allclose(Ts[0], rest[0])
    np.testing.assert_allclose(pre[0], [0.5 - SETTLE_DELTA, 1.0])  # the joint the synergy leaves alone stays
    np.testing.assert_allclose(sq[0], [0.52, 1.0])  # closed by 0.05, clipped at the range's end
    np.testing.assert_allclose(grasp[1], block["pregrasp_qpos"][1])  # unsimulated: the pre-shape
    np.testing.assert_allclose(Ts[1], T[1]) and np.testing.assert_allclose(sq[1], block["squeeze_qpos"][1])


def test_rest_transforms_round_trip(tmp_path):
    q = np.zeros((3, 2))
    rest = np.tile(np.eye(4), (3, 1, 1))
    rest[:, 2, 3] = [0.01, 0.02, np.nan]
    hand = {"synergy": [0, 0, 0], "pregrasp_qpos": q, "grasp_qpos": q, "squeeze_qpos": q, "rest_transforms": rest,
            "joint_names": ("a", "b"), "synergy_names": ("pinch",)}
    trimesh.creation.box().export(tmp_path / "box.stl")
    write_grasp_file(tmp_path / "h.h5", _set(hand=hand))
    g = read_grasp_file(tmp_path / "h.h5")
    np.testing.assert_array_equal(g.hand["rest_transforms"], rest)
    assert g.select([1]).hand["rest_transforms"].shape == (1, 4, 4)
