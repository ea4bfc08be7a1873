"""``qdgset bench fidelity`` and the agreement figures it is built on (qdgset.sim.metrics)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
import trimesh

from qdgset.bench.fidelity import default_acronym_dir, load_cases, run_bench
from qdgset.cli import main
from qdgset.grippers import panda
from qdgset.sim.metrics import confusion, from_counts, pool


def test_kappa_and_counts():
    c = confusion([1, 1, 0, 0, 1, 0], [1, 0, 0, 1, 1, 0])
    assert (c["tp"], c["fp"], c["fn"], c["tn"]) == (2, 1, 1, 2)
    assert c["agreement"] == pytest.approx(4 / 6) and c["precision"] == pytest.approx(2 / 3) and c["recall"] == pytest.approx(2 / 3)
    assert c["kappa"] == pytest.approx((4 / 6 - 0.5) / 0.5)
    # Plain accuracy flatters a mostly-negative set; kappa does not.
    ref = np.r_[np.ones(10), np.zeros(90)]
    all_neg = confusion(np.zeros(100), ref)
    assert all_neg["agreement"] == 0.9 and all_neg["kappa"] == 0.0
    assert confusion(ref, ref)["kappa"] == 1.0
    assert confusion(np.ones(5), np.ones(5))["kappa"] == 1.0
    assert math.isnan(confusion([], [])["kappa"])
    assert pool([c, c]) == from_counts(4, 2, 2, 4)
    with pytest.raises(ValueError):
        confusion([1, 0], [1])


def write_acronym_folder(root: Path) -> None:
    """A tiny folder in ACRONYM's layout: one 5 cm cube, grasps across it (held) and in the air (not)."""
    (root / "meshes" / "Box").mkdir(parents=True)
    (root / "grasps").mkdir()
    trimesh.creation.box(extents=[50.0, 50.0, 50.0]).export(root / "meshes" / "Box" / "cube.obj")  # millimetres
    good = [panda.grasp_pose([0, 0, z], [0, 0, -1], [np.cos(a), np.sin(a), 0]) for z in (0.0, 0.005) for a in (0.0, 1.57)]
    air = [panda.grasp_pose([0, 0, 0.3 + 0.01 * k], [0, 0, -1], [1, 0, 0]) for k in range(4)]
    with h5py.File(root / "grasps" / "Box_cube_0.001.h5", "w") as f:
        f["grasps/transforms"] = np.stack(good + air)
        f["grasps/qualities/flex/object_in_gripper"] = np.r_[np.ones(4), np.zeros(4)].astype(np.int64)
        f["object/file"] = "meshes/Box/cube.obj"
        f["object/scale"] = 0.001
        f["object/mass"] = 0.1
        f["object/friction"] = 1.0


def test_bench_on_a_synthetic_acronym_folder(tmp_path, capsys):
    write_acronym_folder(tmp_path / "acr")
    cases = load_cases(tmp_path / "acr", sample=0)
    assert len(cases) == 1 and cases[0].category == "Box"
    np.testing.assert_allclose(cases[0].obj.extents, [0.05, 0.05, 0.05])  # scaled to metres
    fig = run_bench(cases, ["qdg-shake@2"], ["mujoco"], half=True, dr=0, seed=0, threads=1)
    r = fig["runs"]["qdg-shake@2/mujoco"]["pooled"]["robust"]
    assert (r["tp"], r["fp"], r["fn"], r["tn"]) == (4, 0, 0, 4) and r["kappa"] == 1.0
    assert fig["half_dt"]["qdg-shake@2"]["robust"]["kappa"] == 1.0
    out = tmp_path / "fid.json"
    assert main(["bench", "fidelity", "--acronym", str(tmp_path / "acr"), "--protocols", "qdg-shake@2", "--sample", "0",
                 "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "kappa" in printed and "qdg-shake@2/mujoco" in printed
    assert json.loads(out.read_text())["runs"]["qdg-shake@2/mujoco"]["pooled"]["success"]["n"] == 8
    # FleX's and our positive rates by the nearer open finger's start distance (valid poses only)
    rows = fig["by_clearance"]["qdg-shake@2/mujoco"]
    assert 0 < sum(r["grasps"] for r in rows) <= 8
    assert "start distance" in printed


def test_bench_user_errors(tmp_path, capsys):
    assert main(["bench", "fidelity", "--acronym", str(tmp_path / "nosuch")]) == 2
    assert "--acronym" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["bench", "fidelity", "--acronym", str(tmp_path / "empty")]) == 2
    assert main(["bench", "fidelity", "--engines", "flex"]) == 2


@pytest.mark.skipif(not (default_acronym_dir() / "grasps").is_dir(), reason="needs ../shared/acronym (the ACRONYM calibration set)")
def test_bench_on_the_calibration_set_runs(capsys):
    assert main(["bench", "fidelity", "--objects", "Bottle_3ae3", "--sample", "10", "--protocols", "qdg-shake@2"]) == 0
    assert "robust" in capsys.readouterr().out


def test_width_table(tmp_path):
    """The 5 cm box sits 5 cm wide between the open fingers; poses off the object have no width."""
    write_acronym_folder(tmp_path / "acr")
    cases = load_cases(tmp_path / "acr", sample=0)
    fig = run_bench(cases, ["qdg-shake@2"], ["mujoco"], half=False, dr=0, seed=0, threads=1)
    at = {r["from_m"]: r["grasps"] for r in fig["by_width"]["qdg-shake@2/mujoco"]}
    # the four grasps on the box (5.0 cm wide: on the 5 cm bin edge to within 0.1 mm)
    assert at[0.04] + at[0.05] == 4 and sum(at.values()) == 4
    assert [r["mm"] for r in fig["flex_self"]] == [2.0, 3.0, 5.0, 10.0]


def test_flex_self_agreement_pairs_neighbours():
    """Neighbours: pad centres within d mm, orientations within d degrees, the half-turn about the
    approach axis being the same grasp; a quarter turn or 5 cm away is not a neighbour."""
    from types import SimpleNamespace

    from qdgset.bench.fidelity import flex_self_agreement

    def pose(x_mm, y_mm, z_mm, yaw):
        t = np.eye(4)
        c, s_ = np.cos(yaw), np.sin(yaw)
        t[:3, :3] = [[c, -s_, 0], [s_, c, 0], [0, 0, 1]]
        t[:3, 3] = np.array([x_mm, y_mm, z_mm]) / 1000.0
        return t

    T = np.stack([pose(0, 0, 0, 0), pose(1, 0, 0, 0), pose(0, 1, 0, np.pi), pose(0, 0, 1, np.pi / 2), pose(50, 0, 0, 0)])
    case = SimpleNamespace(all_transforms=T, all_flex=np.array([1, 1, 0, 0, 0], bool))
    rows = {r["mm"]: r for r in flex_self_agreement([case])}
    assert rows[2.0]["pairs"] == 3  # A–B agree, A–C and B–C do not
    assert abs(rows[2.0]["agreement"] - 1 / 3) < 1e-12


def test_default_protocols_are_two_and_later_ones_meet_the_first(tmp_path, capsys):
    """The default list was {default, "qdg-shake"}: the bare name is the latest version, i.e. the
    default itself, so the default protocol ran twice and @1 never. Later protocols are compared
    with the first asked."""
    from qdgset.sim.protocol import DEFAULT_PROTOCOL

    write_acronym_folder(tmp_path / "acr")
    out = tmp_path / "fid.json"
    assert main(["bench", "fidelity", "--acronym", str(tmp_path / "acr"), "--sample", "0", "--json", str(out)]) == 0
    fig = json.loads(out.read_text())
    assert list(fig["runs"]) == [f"{DEFAULT_PROTOCOL}/mujoco", "qdg-shake@1/mujoco"]
    between = fig["between"][f"qdg-shake@1 vs {DEFAULT_PROTOCOL}"]
    assert between["success"]["n"] == 8 and between["robust"]["kappa"] == 1.0  # the cube: both hold the same 4
    assert "protocols against the first one asked" in capsys.readouterr().out
    assert main(["bench", "fidelity", "--acronym", str(tmp_path / "acr"), "--sample", "0", "--protocols",
                 f"{DEFAULT_PROTOCOL},qdg-shake,{DEFAULT_PROTOCOL}", "--json", str(out)]) == 0
    fig = json.loads(out.read_text())
    assert list(fig["runs"]) == [f"{DEFAULT_PROTOCOL}/mujoco"] and fig["between"] == {}  # qdg-shake = the latest = the default
