from __future__ import annotations

import json

import pytest

from qdgset.cli import main
from qdgset.dataset.catalog import open_catalog
from qdgset.dataset.loaders import load_dataset_grasps
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.folder import Dataset
from qdgset.dataset.graspfile import file_sha256, read_grasp_file
from qdgset.dataset.ops import merge_datasets, subset_dataset

from ._helpers import make_dataset


@pytest.fixture
def ds(tmp_path):
    return make_dataset(tmp_path / "ds", names=("small", "big", "small_aug0"),
                        sizes=[(0.04, 0.04, 0.04), (0.2, 0.2, 0.2), (0.05, 0.04, 0.04)])


def test_subset_filters(tmp_path, ds):
    rep = subset_dataset(ds, tmp_path / "a", max_size=0.1)
    assert rep.objects == 2 and {n for n, _ in rep.skipped} == {"big"}
    with open_catalog(tmp_path / "a") as cat:
        assert cat.names() == ["small", "small_aug0"]
        rec = cat.get("small")
        # copied byte for byte, checksums preserved, relative links intact
        assert rec.grasp_sha256 == file_sha256(tmp_path / "a" / rec.grasp_file)
        assert read_grasp_file(tmp_path / "a" / rec.grasp_file).mesh_path() == cat.absolute(rec.mesh_file)
        assert json.loads(cat.get_meta("subset_of"))["filters"]["max_size"] == 0.1
    assert subset_dataset(ds, tmp_path / "b", kind="augmented").objects == 1
    assert subset_dataset(ds, tmp_path / "c", kind="core", min_size=0.1).objects == 1
    with pytest.raises(DatasetError, match="--source nope: no object .* comes from that source .*procedural"):
        subset_dataset(ds, tmp_path / "d", sources=["nope"])  # was a silent empty subset (issue 9)
    assert not (tmp_path / "d").exists()
    rep = subset_dataset(ds, tmp_path / "e", min_quality=0.5)
    for name, g in load_dataset_grasps(tmp_path / "e", verify=True).items():
        assert (g.quality >= 0.5).all() and len(g) > 0
        assert g.run["subset_min_quality"] == 0.5
        with open_catalog(tmp_path / "e") as cat:
            assert cat.get(name).grasps == len(g)
    with pytest.raises(DatasetError, match="not empty"):
        subset_dataset(ds, tmp_path / "a")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_subset_refuses_tampered_source(tmp_path, ds):
    mesh = ds / "meshes" / "big.obj"
    mesh.write_bytes(mesh.read_bytes() + b"\n# edited\n")
    with pytest.raises(DatasetError, match="'big'.*checksum"):
        subset_dataset(ds, tmp_path / "x")
    assert not (tmp_path / "x").exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".x")]


def test_merge_ok_and_provenance(tmp_path):
    a = make_dataset(tmp_path / "a", names=("m1", "m2"), seed=0)
    b = make_dataset(tmp_path / "b", names=("m3",), seed=5, code_version="other")
    # the same object with the same files in both datasets is kept once
    c = make_dataset(tmp_path / "c", names=("m1",), seed=0)
    rep = merge_datasets([a, b, c], tmp_path / "m")
    assert rep.objects == 3
    with open_catalog(tmp_path / "m") as cat:
        assert cat.names() == ["m1", "m2", "m3"]
        assert cat.get("m3").code_version == "other"
        src = json.loads(cat.get_meta("merged_from"))
        assert [s["code_versions"] for s in src] == [["test"], ["other"], ["test"]]
    assert set(load_dataset_grasps(tmp_path / "m", verify=True)) == {"m1", "m2", "m3"}


def test_merge_conflicts(tmp_path):
    a = make_dataset(tmp_path / "a", names=("mug",), sizes=[(0.05, 0.05, 0.1)])
    b = make_dataset(tmp_path / "b", names=("mug",), sizes=[(0.06, 0.05, 0.1)])
    with pytest.raises(DatasetError, match="conflict: object 'mug'.*different meshes"):
        merge_datasets([a, b], tmp_path / "m")
    assert not (tmp_path / "m").exists()
    c = make_dataset(tmp_path / "c", names=("mug",), sizes=[(0.05, 0.05, 0.1)], protocol="qdg-gravity@1")
    with pytest.raises(DatasetError, match="conflict: object 'mug' was labelled under protocol"):
        merge_datasets([a, c], tmp_path / "m")
    d = make_dataset(tmp_path / "d", names=("cup",), protocol="qdg-gravity@1")
    with pytest.raises(DatasetError, match="different protocols"):
        merge_datasets([a, d], tmp_path / "m")
    assert merge_datasets([a, d], tmp_path / "m", allow_mixed_protocols=True).objects == 2
    # the same object searched twice (different seeds): refused unless told what to do
    e = make_dataset(tmp_path / "e", names=("mug",), sizes=[(0.05, 0.05, 0.1)], seed=9)
    with pytest.raises(DatasetError, match="'mug' has different grasp files.*--on-duplicate"):
        merge_datasets([a, e], tmp_path / "m2")
    rep = merge_datasets([a, e], tmp_path / "m2", on_duplicate="concat")
    g = load_dataset_grasps(tmp_path / "m2")["mug"]
    assert len(g) == 40 and g.run["evaluations_total"] == 400
    assert merge_datasets([a, e], tmp_path / "m3", on_duplicate="first").grasps == 20


def test_merge_refuses_bad_provenance_and_corrupt(tmp_path):
    a = make_dataset(tmp_path / "a", names=("x", "y"))
    b = make_dataset(tmp_path / "b", names=("z",))
    with Dataset.open(b) as ds:
        ds.catalog.update("z", protocol="qdg-shake@2")
    with pytest.raises(DatasetError, match="'z'.*protocol.*provenance mismatch"):
        merge_datasets([a, b], tmp_path / "m")
    c = make_dataset(tmp_path / "c", names=("w",))
    p = c / "grasps" / "w.h5"
    p.write_bytes(p.read_bytes()[:500])
    with pytest.raises(DatasetError, match="'w'.*checksum"):
        merge_datasets([a, c], tmp_path / "m")
    with Dataset.open(c) as ds:  # even with a matching checksum, a truncated file is refused
        ds.catalog.update("w", grasp_sha256=file_sha256(p))
    with pytest.raises(DatasetError, match="w.h5"):
        merge_datasets([a, c], tmp_path / "m")


def test_cli_subset_merge_info(tmp_path, ds, capsys):
    assert main(["subset", str(ds), "--out", str(tmp_path / "s"), "--core-only", "--max-size", "0.1"]) == 0
    assert "1 objects" in capsys.readouterr().out
    other = make_dataset(tmp_path / "o", names=("other",))
    assert main(["merge", str(tmp_path / "s"), str(other), "--out", str(tmp_path / "m")]) == 0
    capsys.readouterr()
    assert main(["info", str(tmp_path / "m")]) == 0
    out = capsys.readouterr().out
    assert "2 objects" in out and "procedural" in out and "qdg-shake@1" in out
    assert main(["info", str(tmp_path / "m"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["by_status"]["done"] == 2 and info["grasps"] == 20 + 20
    # user errors: one line, exit status 2
    assert main(["merge", str(ds), str(ds / "nope"), "--out", str(tmp_path / "x")]) == 2
    assert "no such dataset folder" in capsys.readouterr().err
    assert main(["info", str(tmp_path)]) == 2
