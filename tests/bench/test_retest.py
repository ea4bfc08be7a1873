"""``qdgset bench retest``: labelled grasps tried again with fresh seeds (qdgset.bench.retest)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from qdgset.bench.retest import summarise
from qdgset.cli import main


@pytest.fixture(scope="module")
def searched(tmp_path_factory):
    """A small search file on a 5 cm cube under the paper's k-of-k label (fast protocol, 2 ms)."""
    d = tmp_path_factory.mktemp("retest")
    mesh = d / "cube.obj"
    trimesh.creation.box(extents=[0.05, 0.05, 0.05]).export(mesh)
    out = d / "cube.h5"
    assert main(["search", str(mesh), "--mass", "0.1", "--protocol", "qdg-shake-fast@3", "--budget", "250",
                 "--batch", "100", "--quiet", "--out", str(out)]) == 0
    return out


def test_retest_prints_precision_calibration_and_voxels(searched, tmp_path, capsys):
    js = tmp_path / "rt.json"
    assert main(["bench", "retest", str(searched), "--trials", "4", "--seed", "303", "--json", str(js)]) == 0
    text = capsys.readouterr().out
    assert "precision" in text and "calibration" in text and "k-of-k@1(k=3)" in text
    fig = json.loads(js.read_text())
    row = fig["objects"][0]
    assert row["robust"] > 0 and 0.0 <= row["precision"] <= 1.0
    assert 0 < row["retest_robust_voxels"] <= row["robust"]  # one elite per voxel
    assert row["retest_robust_per_1000"] == pytest.approx(1000 * row["retest_robust_voxels"] / row["evaluations_total"])
    assert sum(c["grasps"] for c in fig["calibration"]) >= row["robust"]
    # the same seed gives the same figures (fresh noise is drawn per seed, grasp and re-trial)
    js2 = tmp_path / "rt2.json"
    assert main(["bench", "retest", str(searched), "--trials", "4", "--seed", "303", "--json", str(js2)]) == 0
    assert json.loads(js2.read_text())["objects"] == fig["objects"]


def test_summarise_counts():
    part = {"name": "o", "rule": "r", "p0": 0.8, "protocol": "p", "evaluations_total": 1000,
            "robust": np.array([1, 1, 1, 0], bool), "estimate": np.array([0.9, 0.9, 0.95, 0.3]),
            "fresh": np.array([10, 7, 8, 2]), "trials": 10, "voxel": np.array([[0, 0, 0], [0, 0, 1], [0, 0, 0], [1, 1, 1]])}
    out = summarise([part])
    row = out["objects"][0]
    assert row["robust"] == 3 and row["precision"] == pytest.approx(2 / 3)  # 10 and 8 of 10 hold, 7 does not
    assert row["retest_robust_voxels"] == 1  # both that hold share a voxel
    assert row["retest_robust_per_1000"] == pytest.approx(1.0)
    assert out["pooled"]["robust"] == 3


@pytest.mark.parametrize("args, msg", [
    (["--trials", "0"], "--trials"),
    (["--p0", "1.5"], "--p0"),
    (["--p0", "0"], "--p0"),
    (["--seed", "0"], "fresh"),  # the search's own seed
    (["--workers", "0"], "--workers"),
])
def test_bad_arguments_are_one_line_and_write_nothing(searched, tmp_path, capsys, args, msg):
    js = tmp_path / "rt.json"
    assert main(["bench", "retest", str(searched), *args, "--json", str(js)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and msg in err[0] and not js.exists()


def test_a_file_without_labels_or_no_file_is_one_line(tmp_path, capsys):
    import h5py

    bad = tmp_path / "nolabels.h5"
    with h5py.File(bad, "w") as f:
        f["grasps/transforms"] = np.repeat(np.eye(4)[None], 2, axis=0)
    for target in (bad, tmp_path / "missing.h5", tmp_path):
        assert main(["bench", "retest", str(target), "--json", str(tmp_path / "x.json")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and not (tmp_path / "x.json").exists()


def test_p0_and_confidence_on_search_and_evaluate_are_checked(tmp_path, capsys):
    mesh = tmp_path / "cube.obj"
    trimesh.creation.box(extents=[0.05, 0.05, 0.05]).export(mesh)
    np.save(tmp_path / "p.npy", np.repeat(np.eye(4)[None], 2, axis=0))
    for cmd in (["search", str(mesh), "--budget", "50", "--out", str(tmp_path / "s.h5")],
                ["evaluate", str(mesh), str(tmp_path / "p.npy"), "--out", str(tmp_path / "e.h5")]):
        for extra in (["--p0", "1.2"], ["--confidence", "0"], ["--p0", "0.7", "--protocol", "qdg-shake@3"]):
            assert main(cmd + extra) == 2
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1
        assert not (tmp_path / "s.h5").exists() and not (tmp_path / "e.h5").exists()


def test_a_dataset_is_retested_object_by_object_with_its_own_preparation(tmp_path, capsys):
    """A generated dataset (a core and its augmentation, the sequential label): every done object is
    re-tested, the augmentation with the convex parts the dataset made for it."""
    from qdgset.pipeline.config import parse_config
    from qdgset.pipeline.runner import generate

    out = tmp_path / "ds"
    cfg = parse_config({"budget": 150, "batch_size": 50, "protocol": "qdg-shake-fast", "augmentation": {"count": 1},
                        "sources": [{"kind": "builtin", "options": {"names": ["box_small"]}}]})
    generate(cfg, out, workers=0, progress=False, quiet=True, report=False)
    js = tmp_path / "rt.json"
    assert main(["bench", "retest", str(out), "--trials", "2", "--workers", "2", "--json", str(js)]) == 0
    fig = json.loads(js.read_text())
    assert sorted(r["object"] for r in fig["objects"]) == ["box_small", "box_small_aug000"]
    assert all(r["rule"].startswith("bayes@1") for r in fig["objects"])
    assert main(["bench", "retest", str(out), "--objects", "nosuch", "--json", str(tmp_path / "x.json")]) == 2
    assert "nosuch" in capsys.readouterr().err and not (tmp_path / "x.json").exists()


def test_a_hand_file_is_retested_with_its_recorded_synergies(tmp_path):
    """A hand's grasps are re-tried with the synergy each one was found with (its file's hand block)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from hands_helpers import toy_hand

    mesh = tmp_path / "ball.obj"
    trimesh.creation.icosphere(radius=0.02, subdivisions=2).export(mesh)
    out = tmp_path / "ball.h5"
    assert main(["search", str(mesh), "--mass", "0.03", "--gripper", str(toy_hand(tmp_path)), "--budget", "120",
                 "--batch", "40", "--quiet", "--out", str(out)]) == 0
    js = tmp_path / "rt.json"
    assert main(["bench", "retest", str(out), "--trials", "2", "--seed", "303", "--json", str(js)]) == 0
    doc = json.loads(js.read_text())
    assert doc["objects"][0]["protocol"] == "qdg-hand@2"
