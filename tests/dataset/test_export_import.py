from __future__ import annotations

import json
import os
import sys

import h5py
import numpy as np
import pytest
import trimesh

from qdgset.cli import main
from qdgset.dataset.acronym import ACRONYM_PROTOCOL, import_acronym, read_acronym_file
from qdgset.dataset.catalog import open_catalog
from qdgset.dataset.loaders import load_dataset_grasps
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.export import export_dataset

from ._helpers import make_dataset, make_grasps, write_box


@pytest.fixture
def ds(tmp_path):
    return make_dataset(tmp_path / "ds", names=("a", "b"))


def acronym_load(filename, mesh_root_dir):
    """ACRONYM's load_grasps + load_mesh, re-written: plain h5py and trimesh, documented keys only."""
    data = h5py.File(filename, "r")
    T = np.array(data["grasps/transforms"])
    success = np.array(data["grasps/qualities/flex/object_in_gripper"])
    mesh_fname = data["object/file"][()].decode("utf-8")
    mesh_scale = data["object/scale"][()]
    data.close()
    mesh = trimesh.load(os.path.join(mesh_root_dir, mesh_fname)).apply_scale(mesh_scale)
    return T, success, mesh


def test_export_acronym(tmp_path, ds):
    index = export_dataset(ds, tmp_path / "x", "acronym")
    src = load_dataset_grasps(ds)
    assert [o["name"] for o in index["objects"]] == ["a", "b"]
    for o in index["objects"]:
        T, success, mesh = acronym_load(str(tmp_path / "x" / o["file"]), str(tmp_path / "x"))
        np.testing.assert_array_equal(T, src[o["name"]].transforms)
        np.testing.assert_array_equal(success, src[o["name"]].labels["robust"])
        assert mesh.extents.max() == pytest.approx(0.08)
        with h5py.File(tmp_path / "x" / o["file"]) as f:
            assert "grasps/qualities/qdgset" not in f and f["object/mass"][()] == 0.2
    # and our own ACRONYM reader reads the export back
    a = read_acronym_file(tmp_path / "x" / "grasps" / "a.h5")
    assert a.mesh_file == "meshes/a.obj" and a.mass == 0.2


def test_export_json_and_zarr(tmp_path, ds):
    export_dataset(ds, tmp_path / "j", "json", success_only=True)
    d = json.loads((tmp_path / "j" / "a.json").read_text())
    g = load_dataset_grasps(ds, success_only=True)["a"]
    np.testing.assert_allclose(np.array(d["transforms"]), g.transforms)
    assert d["quality_flex_object_in_gripper"] == g.labels["robust"].tolist()
    assert all(q is None or 0 <= q <= 1 for q in d["labels"]["quality"])
    assert d["object"] == "meshes/a.obj" and (tmp_path / "j" / d["object"]).is_file()
    assert json.loads((tmp_path / "j" / "index.json").read_text())["format"] == "json"

    zarr = pytest.importorskip("zarr")
    export_dataset(ds, tmp_path / "z", "zarr")
    root = zarr.open_group(str(tmp_path / "z" / "grasps.zarr"), mode="r")
    sets = load_dataset_grasps(ds)
    assert root["transforms"].shape == (sum(len(s) for s in sets.values()), 4, 4)
    np.testing.assert_array_equal(root["transforms"][:len(sets["a"])], sets["a"].transforms)
    np.testing.assert_array_equal(np.isnan(root["quality"][:]), np.concatenate([np.isnan(s.quality) for s in sets.values()]))
    # per-object metadata in arrays (format 2), not JSON attributes
    assert list(root["objects/name"][:]) == ["a", "b"] and root.attrs["version"] == 2
    assert root["objects/offset"][:].tolist() == [0, len(sets["a"]), len(sets["a"]) + len(sets["b"])]
    assert json.loads(str(root["objects/run"][1]))["seed"] == sets["b"].run["seed"]
    assert root["object_index"][:].max() == 1


def test_export_zarr_missing(tmp_path, ds, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "zarr", None)
    assert main(["export", str(ds), "--format", "zarr", "--out", str(tmp_path / "z")]) == 2
    assert "pip install 'qdgset[zarr]'" in capsys.readouterr().err


def write_acronym(root, name="Box_abc123_0.5", scale=0.5, n=12, seed=0):
    """An ACRONYM-style file: grasps/<name>.h5 naming meshes/Box/abc123.obj (unscaled, 2x too big)."""
    mesh = write_box(root / "meshes" / "Box" / "abc123.obj", (0.1, 0.12, 0.16))
    g = make_grasps(n, seed=seed)
    oig = (np.arange(n) % 3 == 0).astype(np.float64)
    p = root / "grasps" / f"{name}.h5"
    p.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(p, "w") as f:
        f["grasps/transforms"] = g.transforms
        f["grasps/qualities/flex/object_in_gripper"] = oig
        f["object/file"] = np.bytes_("meshes/Box/abc123.obj")
        f["object/scale"] = scale
        f["object/mass"] = 0.15
    return p, g.transforms, oig, mesh


def test_import_acronym_derived_labels(tmp_path):
    p, T, oig, _ = write_acronym(tmp_path / "acr")
    rep = import_acronym([p], tmp_path / "ds")
    assert rep.objects == 1
    g = load_dataset_grasps(tmp_path / "ds", verify=True)["Box_abc123_0.5"]
    np.testing.assert_array_equal(g.transforms, T)
    np.testing.assert_array_equal(g.extra_qualities["acronym/object_in_gripper"], oig)
    np.testing.assert_array_equal(g.labels["robust"], oig.astype(np.int8))
    assert g.run["protocol"] == ACRONYM_PROTOCOL and g.obj.mass == 0.15 and g.obj.scale == 1.0
    # the scale is baked into the dataset's mesh: the grasp frame is the mesh file's frame
    assert trimesh.load(g.mesh_path()).extents == pytest.approx([0.05, 0.06, 0.08])
    with open_catalog(tmp_path / "ds") as cat:
        rec = cat.get("Box_abc123_0.5")
        assert rec.source == "acronym" and rec.extra["acronym_scale"] == 0.5 and rec.status == "done"
    # a second run skips what is done; an export round-trips through ACRONYM's loader
    assert import_acronym([p], tmp_path / "ds").skipped == [("Box_abc123_0.5", "already imported")]
    export_dataset(tmp_path / "ds", tmp_path / "x", "acronym")
    T2, s2, mesh = acronym_load(str(tmp_path / "x" / "grasps" / "Box_abc123_0.5.h5"), str(tmp_path / "x"))
    np.testing.assert_array_equal(T2, T)
    np.testing.assert_array_equal(s2, oig)


def test_import_acronym_relabel(tmp_path):
    p, T, oig, _ = write_acronym(tmp_path / "acr", scale=1.0)
    calls = []

    def relabel(mesh_path, transforms, mass):
        calls.append((mesh_path, transforms.shape, mass))
        n = len(transforms)
        valid = np.ones(n, np.int8)
        success = (np.arange(n) % 2 == 0).astype(np.int8)
        return dict(valid=valid, touched=success, success=success, fitness=2 * success, robust=success,
                    quality=np.where(success, 0.7, np.nan), dr_holds=7 * success, dr_trials=10 * success,
                    protocol="qdg-shake@1", seed=3)

    import_acronym([p], tmp_path / "ds", relabel=relabel)
    (mesh_path, shape, mass), = calls
    assert mesh_path.is_file() and mesh_path.parent.name == "meshes" and shape == (12, 4, 4) and mass == 0.15
    g = load_dataset_grasps(tmp_path / "ds")["Box_abc123_0.5"]
    np.testing.assert_array_equal(g.labels["success"], np.arange(12) % 2 == 0)
    np.testing.assert_array_equal(g.extra_qualities["acronym/object_in_gripper"], oig)
    assert g.run["protocol"] == "qdg-shake@1" and g.run["seed"] == 3 and g.run["method"] == "acronym-relabel"
    assert g.run["evaluations_total"] == 12 + 60 and g.run["evaluations_valid_first"] == 12


def test_import_acronym_errors(tmp_path, capsys):
    p, *_ = write_acronym(tmp_path / "acr")
    (tmp_path / "acr" / "meshes" / "Box" / "abc123.obj").unlink()
    with pytest.raises(DatasetError, match="mesh 'meshes/Box/abc123.obj' not found.*--mesh-root"):
        import_acronym([p], tmp_path / "ds")
    bad = tmp_path / "bad.h5"
    with h5py.File(bad, "w") as f:
        f["grasps/transforms"] = np.zeros((3, 4, 4))
    assert main(["import-acronym", str(bad), "--out", str(tmp_path / "ds2")]) == 2
    assert "object_in_gripper" in capsys.readouterr().err
    p2, *_ = write_acronym(tmp_path / "acr2", name="ok")
    assert main(["import-acronym", str(bad), str(p2), "--out", str(tmp_path / "ds3"), "--keep-going"]) == 1
    with open_catalog(tmp_path / "ds3") as cat:
        assert cat.names(status="done") == ["ok"]


def test_cli_import_export(tmp_path, capsys):
    p, *_ = write_acronym(tmp_path / "acr")
    assert main(["import-acronym", str(p), "--out", str(tmp_path / "ds")]) == 0
    assert main(["export", str(tmp_path / "ds"), "--format", "json", "--out", str(tmp_path / "j")]) == 0
    assert "1 objects, 12 grasps (json)" in capsys.readouterr().out


def test_import_acronym_sim_relabel(tmp_path):
    """The --relabel path with qdgset's own evaluator on a box (a few poses, no DR beyond 2)."""
    pytest.importorskip("qdgset.sim.trial")

    root = tmp_path / "acr"
    write_box(root / "meshes" / "box.obj", (0.04, 0.04, 0.1))
    T = np.tile(np.eye(4), (3, 1, 1))
    T[:, :3, :3] = np.diag([1.0, -1.0, -1.0])  # approach (+z) pointing down at the box top
    T[:, 2, 3] = [0.0, 0.12, 0.5]  # penetrating, a top grasp, far away
    with h5py.File(root / "g.h5", "w") as f:
        f["grasps/transforms"] = T
        f["grasps/qualities/flex/object_in_gripper"] = np.ones(3)
        f["object/file"] = np.bytes_("meshes/box.obj")
        f["object/scale"] = 1.0
        f["object/mass"] = 0.1
    assert main(["import-acronym", str(root / "g.h5"), "--out", str(tmp_path / "ds"), "--relabel", "--dr", "2"]) == 0
    g = load_dataset_grasps(tmp_path / "ds")["g"]
    np.testing.assert_array_equal(g.labels["valid"], [0, 1, 1])
    assert g.labels["success"][2] == 0 and g.run["protocol"].startswith("qdg-shake@") and "protocol_settings" in g.run
    assert g.run["evaluations_total"] >= 2 and g.obj.mass == pytest.approx(0.1)
    np.testing.assert_array_equal(g.extra_qualities["acronym/object_in_gripper"], [1, 1, 1])
