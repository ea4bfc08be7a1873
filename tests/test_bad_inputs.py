"""User errors end in one line naming the path or argument, exit status 2, no traceback; output
locations are checked before any simulation (issue 9's cases)."""

from __future__ import annotations

import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import trimesh

from qdgset.cli import main

needs_proc = pytest.mark.skipif(not Path("/proc").is_dir() or not sys.platform.startswith("linux"), reason="needs Linux /proc")


@pytest.fixture
def files(tmp_path):
    trimesh.creation.box(extents=(0.04, 0.05, 0.06)).export(tmp_path / "box.obj")
    np.save(tmp_path / "poses.npy", np.tile(np.eye(4), (2, 1, 1)))
    (tmp_path / "some.stl").write_text("solid x\nendsolid x\n")
    return tmp_path


def _one_line_error(capsys, *needles):
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def no_simulation(monkeypatch):
    """Fail the test if anything gets to the simulator."""
    import qdgset.sim.trial as trial

    def boom(*a, **k):
        raise AssertionError("simulation started before the output location was checked")

    monkeypatch.setattr(trial.Evaluator, "evaluate", boom)
    import qdgset.search.methods as methods

    monkeypatch.setattr(methods, "build_search", boom)


@needs_proc
def test_evaluate_out_in_proc(files, capsys, no_simulation):
    assert main(["evaluate", str(files / "box.obj"), str(files / "poses.npy"), "--out", "/proc/e.h5"]) == 2
    _one_line_error(capsys, "--out /proc/e.h5", "/proc")


def test_evaluate_out_below_a_file(files, capsys, no_simulation):
    out = files / "some.stl" / "e.h5"
    assert main(["evaluate", str(files / "box.obj"), str(files / "poses.npy"), "--out", str(out)]) == 2
    _one_line_error(capsys, "--out", "some.stl is a file, not a folder")


def test_evaluate_out_is_a_folder(files, capsys, no_simulation):
    (files / "d.h5").mkdir()
    assert main(["evaluate", str(files / "box.obj"), str(files / "poses.npy"), "--out", str(files / "d.h5")]) == 2
    _one_line_error(capsys, "is a folder")


@needs_proc
def test_search_out_in_proc_fails_before_the_search(files, capsys, no_simulation):
    assert main(["search", str(files / "box.obj"), "--budget", "50", "--out", "/proc/s.h5"]) == 2
    _one_line_error(capsys, "--out /proc/s.h5")


def test_search_out_wrong_suffix(files, capsys, no_simulation):
    assert main(["search", str(files / "box.obj"), "--out", str(files / "s.txt")]) == 2
    _one_line_error(capsys, "expected a .h5 or .hdf5")


def test_generate_missing_source_root(files, capsys, no_simulation):
    cfg = files / "job.toml"
    cfg.write_text('[[sources]]\nkind = "folder"\nroot = "no_such_dir"\n')
    assert main(["generate", str(cfg), "--out", str(files / "ds")]) == 2
    _one_line_error(capsys, "no_such_dir")
    assert not (files / "ds").exists()


@needs_proc
def test_generate_out_in_proc(files, capsys, no_simulation):
    assert main(["generate", "--out", "/proc/ds"]) == 2
    _one_line_error(capsys, "/proc/ds")


def test_augment_and_show_grasp_outputs(files, capsys):
    assert main(["augment", str(files / "box.obj"), "--n", "1", "--out", str(files / "some.stl" / "augs")]) == 2
    _one_line_error(capsys, "--out", "some.stl is a file")


def _dataset(root: Path) -> Path:
    sys.path.insert(0, str(Path(__file__).parent))
    from dataset._helpers import make_dataset

    return make_dataset(root)


def test_subset_unknown_source(tmp_path, capsys):
    ds = _dataset(tmp_path / "ds")
    assert main(["subset", str(ds), "--source", "nosuch", "--out", str(tmp_path / "sub")]) == 2
    _one_line_error(capsys, "--source nosuch", "procedural")
    assert not (tmp_path / "sub").exists()


def test_info_on_a_file(tmp_path, capsys):
    ds = _dataset(tmp_path / "ds")
    (tmp_path / "notes.txt").write_text("x")
    assert main(["info", str(tmp_path / "notes.txt")]) == 2
    _one_line_error(capsys, "notes.txt: is a file, not a dataset folder")
    # a grasp file is summarised
    g = next((ds / "grasps").glob("*.h5"))
    assert main(["info", str(g)]) == 0
    out = capsys.readouterr().out
    assert "grasp file of" in out and "robust" in out and "re-trials per grasp" in out


def test_import_acronym_with_a_relative_out(tmp_path, capsys, monkeypatch):
    """``--out imp6`` used to give ``…/imp6/imp6/grasps/…: no such file`` and a half-made dataset."""
    root = tmp_path / "acr"
    (root / "meshes").mkdir(parents=True)
    trimesh.creation.box(extents=(0.04, 0.05, 0.06)).export(root / "meshes" / "box.obj")
    (root / "grasps").mkdir()
    with h5py.File(root / "grasps" / "cube.h5", "w") as f:
        f["grasps/transforms"] = np.tile(np.eye(4), (3, 1, 1))
        f["grasps/qualities/flex/object_in_gripper"] = np.array([1.0, 0.0, 1.0])
        f["object/file"] = np.bytes_("meshes/box.obj")
        f["object/scale"] = 1.0
        f["object/mass"] = 0.1
    monkeypatch.chdir(tmp_path)
    assert main(["import-acronym", "acr/grasps/cube.h5", "--out", "imp6"]) == 0
    capsys.readouterr()
    assert main(["info", "imp6", "--json"]) == 0
    import json

    info = json.loads(capsys.readouterr().out)
    assert info["by_status"]["done"] == 1 and info["by_status"]["pending"] == 0
    assert (tmp_path / "imp6" / "grasps" / "cube.h5").is_file() and not (tmp_path / "imp6" / "imp6").exists()


def test_show_grasp_and_report_outputs(tmp_path, capsys):
    ds = _dataset(tmp_path / "ds")
    (tmp_path / "f").write_text("x")
    assert main(["show-grasp", str(ds), "box_a", "--out", str(tmp_path / "f" / "g.png")]) == 2
    _one_line_error(capsys, "--out", "f is a file, not a folder")
    assert main(["show-grasp", str(ds), "box_a", "--out", str(tmp_path / "g.jpg")]) == 2
    _one_line_error(capsys, "expected a .png")
    assert main(["report", str(ds), "--out", str(tmp_path / "f" / "rep")]) == 2
    _one_line_error(capsys, "--out", "f is a file, not a folder")
