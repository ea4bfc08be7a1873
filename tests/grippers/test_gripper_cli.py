"""A user's gripper end to end (evaluate, search, gripper check), the mapping between grippers,
the generate config key and the catalog's gripper filter (docs/grippers.md)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import trimesh

from qdgset.cli import main
from qdgset.grippers.load import load_gripper
from qdgset.grippers.retarget import file_gripper, map_poses

DOWN = np.array([0.0, 0.0, -1.0])
X = np.array([1.0, 0.0, 0.0])


@pytest.fixture
def cube_file(tmp_path):
    p = tmp_path / "cube.obj"
    trimesh.creation.box(extents=[0.04, 0.04, 0.04]).export(p)
    return p


def test_user_gripper_runs_evaluate_and_search(tmp_path, toy_spec, cube_file, capsys):
    g = load_gripper(toy_spec)
    poses = np.stack([g.grasp_pose([0, 0, 0], DOWN, X), g.grasp_pose([0, 0, 0.4], DOWN, X)])
    np.save(tmp_path / "p.npy", poses)
    assert main(["evaluate", str(cube_file), str(tmp_path / "p.npy"), "--mass", "0.1", "--gripper", str(toy_spec),
                 "--dr", "2", "--out", str(tmp_path / "e.h5")]) == 0
    with h5py.File(tmp_path / "e.h5") as f:
        assert f["gripper/type"][()].decode() == "toy_gripper"
        assert f["gripper/configuration"][()] == pytest.approx(0.06)
        assert f["run"].attrs["gripper"] == "toy"
        assert list(f["grasps/qualities/qdgset/fitness"][()]) == [2, 0]
    # k of k (@3): 600 trials find robust grasps for a toy hand; the sequential label needs more
    assert main(["search", str(cube_file), "--mass", "0.1", "--gripper", str(toy_spec), "--budget", "600", "--batch", "200",
                 "--protocol", "qdg-shake@3", "--quiet", "--out", str(tmp_path / "s.h5")]) == 0
    with h5py.File(tmp_path / "s.h5") as f:
        assert f["run"].attrs["gripper"] == "toy"
        assert int(np.sum(f["grasps/qualities/qdgset/robust"][()])) > 0
        assert file_gripper(dict(f["run"].attrs)).digest == g.digest  # the file says which hand made it


def test_gripper_check_prints_and_draws(tmp_path, toy_spec, capsys):
    out = tmp_path / "toy.png"
    assert main(["gripper", "check", str(toy_spec), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "opening 60.0 mm" in text and "pad centre (TCP) z 65.0 mm" in text
    assert out.stat().st_size > 10_000
    assert main(["gripper", "check", str(tmp_path / "missing.yaml"), "--out", str(out)]) == 2
    assert "not found" in capsys.readouterr().err
    assert main(["gripper", "list"]) == 0
    assert "wsg50" in capsys.readouterr().out


def test_map_poses_aligns_pad_centres_and_backs_off():
    panda, wsg = load_gripper("panda"), load_gripper("wsg50")
    box = trimesh.creation.box(extents=[0.04, 0.04, 0.10])
    T = wsg.grasp_pose([0, 0, -0.01], DOWN, X)  # the WSG's deep fingers around a tall box
    wide = wsg.grasp_pose([0, 0, -0.01], DOWN, np.array([0.0, 1.0, 0.0]))
    mapped, kept = map_poses(np.stack([T, wide]), wsg, panda)
    assert list(kept) == [0, 1]
    # pad centres coincide, axes unchanged
    for a, b in zip(mapped, np.stack([T, wide])):
        assert np.allclose(a @ [0, 0, panda.tcp_z, 1], b @ [0, 0, wsg.tcp_z, 1])
        assert np.allclose(a[:3, :3], b[:3, :3])
    # across a 40 mm side both fit; the Panda's palm would sit inside the box: backed off until clear
    from qdgset.objects.prepare import prepare_object
    from qdgset.sim.trial import Evaluator

    ev = Evaluator(prepare_object(box, mass=0.1, name="tall"), gripper=panda)
    moved, kept = map_poses(T[None], wsg, panda, box, collides=ev.collides)
    assert ev.collides(mapped[:1])[0] and not ev.collides(moved)[0]
    back = float((mapped[0, :3, 3] - moved[0, :3, 3]) @ mapped[0, :3, 2])
    assert 0 < back <= (wsg.tcp_z - wsg.palm_z) - (panda.tcp_z - panda.palm_z) + 1e-9
    # a side wider than the Panda's 80 mm opening is dropped
    slab = trimesh.creation.box(extents=[0.10, 0.04, 0.04])
    _, kept = map_poses(wsg.grasp_pose([0, 0, 0], DOWN, X)[None], wsg, panda, slab)
    assert len(kept) == 0


def test_bootstrap_from_another_gripper(tmp_path, cube_file, capsys):
    assert main(["search", str(cube_file), "--mass", "0.1", "--budget", "300", "--batch", "150", "--quiet",
                 "--out", str(tmp_path / "panda.h5")]) == 0
    assert main(["search", str(cube_file), "--mass", "0.1", "--gripper", "wsg50", "--bootstrap", str(tmp_path / "panda.h5"),
                 "--stop-after-bootstrap", "--quiet", "--out", str(tmp_path / "wsg.h5")]) == 0
    with h5py.File(tmp_path / "wsg.h5") as f:
        assert "mapped from panda to wsg50" in f["run"].attrs["bootstrap_population"]
        assert int(np.sum(f["grasps/qualities/qdgset/success"][()])) > 0
    assert main(["search", str(cube_file), "--gripper", "wsg50", "--bootstrap", str(tmp_path / "panda.h5"),
                 "--bootstrap-as", "genomes", "--quiet", "--out", str(tmp_path / "w2.h5")]) == 2
    assert "do not carry over" in capsys.readouterr().err
    # show-grasp draws the hand the file records
    assert main(["show-grasp", str(tmp_path / "wsg.h5"), "--out", str(tmp_path / "w.png")]) == 0
    from qdgset.report.glyph import glyph_segments

    wsg = load_gripper("wsg50")
    assert glyph_segments(wsg.max_opening, wsg)[2, 1, 2] == wsg.fingertip_z


def test_generate_config_gripper_and_catalog_filter(tmp_path, toy_spec):
    from qdgset.dataset.catalog import create_catalog
    from qdgset.errors import ConfigError
    from qdgset.pipeline.config import parse_config

    cfg = parse_config({"gripper": "wsg50"})
    assert cfg.gripper == "wsg50" and cfg.result_settings()["gripper"].startswith("wsg50@")
    assert "gripper" not in parse_config({}).result_settings()  # Panda datasets resume as before
    rel = parse_config({"gripper": toy_spec.name}, base_dir=toy_spec.parent)
    assert rel.gripper == str(toy_spec.resolve())
    with pytest.raises(ConfigError, match="gripper"):
        parse_config({"gripper": "robotiq"})
    assert parse_config({"gripper": "Franka"}).gripper == "panda"  # one spelling per gripper
    assert "gripper" not in parse_config({"gripper": "franka"}).result_settings()
    with create_catalog(tmp_path / "ds") as cat:
        cat.add_object("a", "meshes/a.obj", "0" * 64)
        cat.add_object("b", "meshes/b.obj", "1" * 64, extra={"gripper": "wsg50"})
        assert cat.names(gripper="wsg50") == ["b"]
        assert cat.names(gripper="panda") == ["a"]
        assert cat.names(gripper=["panda", "wsg50"]) == ["a", "b"]


@pytest.mark.slow
def test_a_dataset_mixes_grippers_per_source(tmp_path):
    from qdgset.dataset.catalog import open_catalog
    from qdgset.pipeline.config import parse_config
    from qdgset.pipeline.runner import generate

    cfg = parse_config({
        "budget": 150, "batch_size": 75, "augmentation": {"count": 1},
        "sources": [{"kind": "builtin", "options": {"names": "cube_5cm"}},
                    {"kind": "builtin", "options": {"names": "cylinder_can"}, "gripper": "wsg50"}],
    })
    assert list(cfg.result_settings()["source_grippers"].values())[0].startswith("wsg50@")
    generate(cfg, tmp_path / "ds", workers=1, progress=False, quiet=True, report=False)
    with open_catalog(tmp_path / "ds") as cat:
        assert cat.names(gripper="wsg50") == ["cylinder_can", "cylinder_can_aug000"]
        assert cat.names(gripper="panda") == ["cube_5cm", "cube_5cm_aug000"]
        assert all(r.status == "done" for r in cat.objects())
    with h5py.File(tmp_path / "ds" / "grasps" / "cylinder_can_aug000.h5") as f:
        assert f["gripper/type"][()].decode() == "wsg_50" and f["run"].attrs["gripper"] == "wsg50"
    with h5py.File(tmp_path / "ds" / "grasps" / "cube_5cm.h5") as f:
        # every file records its gripper (the run record); only other grippers carry their whole spec
        assert f["gripper/type"][()].decode() == "panda" and f["run"].attrs["gripper"] == "panda"
        assert "gripper_json" not in f["run"].attrs
