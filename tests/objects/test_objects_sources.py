"""Source adapters on synthetic trees laid out like each public set, and the built-in set."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from qdgset.errors import ConfigError
from qdgset.objects.builtin import DEFAULT_SET, PROCEDURAL, builtin_names, builtin_objects, write_procedural
from qdgset.objects.sources import ObjectEntry, iter_source, source_kinds


def put(root: Path, rel: str, mesh: trimesh.Trimesh | None = None) -> Path:
    p = root / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    (mesh if mesh is not None else trimesh.creation.box(extents=(0.04, 0.05, 0.06))).export(p)
    return p


def names(entries) -> list[str]:
    return [e.name for e in entries]


def test_ycb_layouts_variants_and_masses(tmp_path):
    root = tmp_path / "ycb"
    put(root, "002_master_chef_can/google_16k/textured.obj")
    put(root, "002_master_chef_can/tsdf/textured.obj")
    put(root, "003_cracker_box/tsdf/textured.obj")
    put(root, "004_sugar_box/google_16k/nontextured.ply")
    (root / "005_empty").mkdir()
    put(root, "010_flat.stl")
    (root / "masses.json").write_text(json.dumps({"002_master_chef_can": 0.414, "010_flat": 0.1}))
    got = list(iter_source("ycb", root))
    assert names(got) == ["002_master_chef_can", "003_cracker_box", "004_sugar_box", "010_flat"]
    by = {e.name: e for e in got}
    assert by["002_master_chef_can"].path.parts[-2:] == ("google_16k", "textured.obj")
    assert by["003_cracker_box"].extra["variant"] == "tsdf"
    assert by["002_master_chef_can"].mass == pytest.approx(0.414) and by["003_cracker_box"].mass is None
    assert all(e.source == "ycb" and isinstance(e, ObjectEntry) for e in got)
    tsdf = list(iter_source("ycb", root, variant="tsdf"))
    assert names(tsdf) == ["002_master_chef_can", "003_cracker_box", "010_flat"]
    mesh, rep = by["004_sugar_box"].load()
    assert len(mesh.faces) == 12 and rep.format == "ply"
    # an explicit table wins over the file
    again = {e.name: e for e in iter_source("ycb", root, masses={"003_cracker_box": 0.411})}
    assert again["003_cracker_box"].mass == pytest.approx(0.411) and again["002_master_chef_can"].mass is None


@pytest.mark.ycb
def test_shared_ycb_folder(ycb_dir):
    got = list(iter_source("ycb", ycb_dir))
    assert len(got) == 5 and all(e.mass and 0.05 < e.mass < 0.5 for e in got)
    assert {"025_mug", "003_cracker_box"} <= set(names(got))


def test_kit_picks_one_resolution_per_object_and_converts_mm(tmp_path):
    root = tmp_path / "kit"
    mm_box = trimesh.creation.box(extents=(40.0, 50.0, 60.0))
    put(root, "Amicelli/Amicelli_25k_tex.obj", mm_box)
    put(root, "Amicelli/Amicelli_800_tex.obj", mm_box)
    put(root, "CoffeeBox_5k.obj", mm_box)
    put(root, "notes/readme.obj")  # not a KIT name
    got = list(iter_source("kit", root))
    assert names(got) == ["Amicelli", "CoffeeBox"]
    assert got[0].path.name == "Amicelli_25k_tex.obj" and got[1].extra["resolution"] == "5k"
    assert got[0].units == "auto"
    mesh, rep = got[0].load()
    assert rep.units_converted == "mm->m"
    np.testing.assert_allclose(sorted(mesh.extents), [0.04, 0.05, 0.06], rtol=1e-6)
    low = list(iter_source("kit", root, resolution="800"))
    assert low[0].path.name == "Amicelli_800_tex.obj"
    with pytest.raises(ConfigError, match="resolution"):
        list(iter_source("kit", root, resolution="2k"))


def test_3dnet_categories(tmp_path):
    db = tmp_path / "3dnet" / "Cat10_ModelDatabase"
    put(db, "mug/mug_a.ply")
    put(db, "mug/mug_b.ply")
    put(db, "bottle/b1.ply")
    got = list(iter_source("3dnet", tmp_path / "3dnet"))
    assert names(got) == ["bottle_b1", "mug_mug_a", "mug_mug_b"]
    assert [e.category for e in got] == ["bottle", "mug", "mug"]
    assert names(iter_source("3dnet", db)) == names(got)  # the database folder itself
    put(tmp_path / "3dnet" / "Cat60_ModelDatabase", "mug/m.ply")
    both = names(iter_source("3dnet", tmp_path / "3dnet"))
    assert "Cat10_mug_mug_a" in both and "Cat60_mug_m" in both


def test_egad_splits(tmp_path):
    root = tmp_path / "egad"
    mm = trimesh.creation.icosphere(radius=30.0)
    put(root, "egad_train_set/processed_meshes/A0_1.obj", mm)
    put(root, "egad_train_set/processed_meshes/G6_3.obj", mm)
    put(root, "egad_eval_set/B3.obj", mm)
    got = list(iter_source("egad", root))
    assert names(got) == ["train_A0_1", "train_G6_3", "eval_B3"]
    assert got[1].extra == {"split": "train", "difficulty": "G", "complexity": 6}
    assert names(iter_source("egad", root, split="eval")) == ["eval_B3"]
    assert names(iter_source("egad", root / "egad_eval_set", split="eval")) == ["eval_B3"]
    mesh, rep = got[2].load()
    assert rep.units_converted == "mm->m" and mesh.extents.max() == pytest.approx(0.06, rel=1e-3)
    with pytest.raises(ConfigError, match="egad_train_set"):
        list(iter_source("egad", tmp_path / "egad" / "egad_eval_set", split="train"))


def test_shapenetcore_v1_v2_and_taxonomy(tmp_path):
    root = tmp_path / "ShapeNetCore.v2"
    put(root, "03797390/1a2b/models/model_normalized.obj")
    put(root, "03797390/3c4d/models/model_normalized.obj")
    put(root, "02876657/5e6f/model.obj")
    (root / "03797390" / "nomodel").mkdir()
    (root / "taxonomy.json").write_text(json.dumps([{"synsetId": "03797390", "name": "mug", "children": []}]))
    got = list(iter_source("shapenetcore", root))
    assert names(got) == ["02876657_5e6f", "03797390_1a2b", "03797390_3c4d"]
    assert got[0].extra["version"] == 1 and got[1].extra["version"] == 2
    assert got[1].category == "mug" and got[0].category == "02876657"
    assert names(iter_source("shapenet", root, synsets=["02876657"])) == ["02876657_5e6f"]


def test_shapenetsem_units_and_weights(tmp_path):
    root = tmp_path / "ShapeNetSem"
    cm_box = trimesh.creation.box(extents=(4.0, 5.0, 6.0))
    put(root, "models-OBJ/models/abc123.obj", cm_box)
    put(root, "models-OBJ/models/def456.obj")
    (root / "metadata.csv").write_text(
        "fullId,category,wnsynset,wnlemmas,up,front,unit,aligned.dims,isContainerLike,surfaceVolume,"
        "solidVolume,supportSurfaceArea,weight,staticFrictionForce,name,tags\n"
        'wss.abc123,"Mug,Cup",n1,mug,"0,0,1","0,-1,0",0.01,"4,5,6",1,0,0,0,0.35,0,coffee mug,\n'
    )
    got = {e.name: e for e in iter_source("shapenetsem", root)}
    assert set(got) == {"abc123", "def456"}
    a = got["abc123"]
    assert a.scale == pytest.approx(0.01) and a.mass == pytest.approx(0.35) and a.category == "Mug"
    mesh, _ = a.load()
    np.testing.assert_allclose(sorted(mesh.extents), [0.04, 0.05, 0.06], rtol=1e-6)
    assert got["def456"].units == "auto" and got["def456"].mass is None
    assert [e.name for e in iter_source("shapenetsem", root, categories=["cup"])] == ["abc123"]
    assert [e.name for e in iter_source("shapenetsem", root, require_metadata=True)] == ["abc123"]


def test_graspnet_models(tmp_path):
    root = tmp_path / "graspnet"
    put(root, "models/000/nontextured.ply")
    put(root, "models/000/textured.obj")
    put(root, "models/001/textured.obj")
    (root / "models" / "README").mkdir()
    got = list(iter_source("graspnet", root))
    assert names(got) == ["000", "001"]
    assert got[0].path.name == "nontextured.ply" and got[1].path.name == "textured.obj"
    assert names(iter_source("graspnet-1billion", root / "models")) == ["000", "001"]


def test_plain_folder_recursive_with_urdf(tmp_path):
    root = tmp_path / "mine"
    put(root, "a.stl")
    put(root, "sub/b.ply")
    put(root, "sub/deeper/c.glb")
    put(root, "twin/x.obj")
    put(root, "twin/x.stl")
    put(root, ".hidden/secret.obj")
    put(root, "robot/part.obj")
    (root / "robot" / "part.urdf").write_text(
        '<robot name="r"><link name="l"><collision><geometry><mesh filename="part.obj"/></geometry>'
        "</collision></link></robot>"
    )
    (root / "notes.txt").write_text("not a mesh")
    got = list(iter_source("folder", root))
    assert names(got) == ["a", "robot__part", "sub__b", "sub__deeper__c", "twin__x", "twin__x_stl"]
    assert got[1].path.suffix == ".urdf"
    assert names(iter_source("folder", root, recursive=False)) == ["a"]
    for e in got:
        mesh, _ = e.load()
        assert len(mesh.faces) == 12


def test_iter_source_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown object source 'ycbb'"):
        list(iter_source("ycbb", tmp_path))
    with pytest.raises(ConfigError, match="does not exist"):
        list(iter_source("ycb", tmp_path / "missing"))
    with pytest.raises(ConfigError, match="unknown option colour"):
        list(iter_source("ycb", tmp_path, colour="red"))
    with pytest.raises(ConfigError, match="needs a root"):
        list(iter_source("kit"))
    assert set(source_kinds()) >= {"ycb", "kit", "3dnet", "egad", "shapenetcore", "shapenetsem", "graspnet", "folder", "builtin"}


# ------------------------------------------------------------------------------------------------
# built-in set


def test_default_set_is_small_and_loads(tmp_path):
    got = builtin_objects("default", cache_dir=tmp_path / "c")
    assert names(got) == list(DEFAULT_SET) and "mug" in DEFAULT_SET and len(got) <= 6
    for e in got:
        mesh, rep = e.load()
        assert mesh.volume > 0 and rep.watertight
        assert 0.02 < max(mesh.extents) < 0.25


def test_every_procedural_shape(tmp_path):
    got = builtin_objects("procedural", cache_dir=tmp_path)
    assert names(got) == list(PROCEDURAL)
    for e in got:
        mesh, rep = e.load()
        assert rep.watertight and mesh.volume > 0 and not rep.repair.changed, e.name
        np.testing.assert_allclose(0.5 * mesh.bounds.sum(0), 0, atol=1e-9)  # centred
    cube = {e.name: e for e in got}["cube_5cm"].load()[0]
    assert cube.extents.min() < 0.08  # fits the Panda's 8 cm opening
    concave = {e.name: e for e in got}["l_shape"].load()[0]
    assert concave.volume < 0.8 * concave.convex_hull.volume


def test_procedural_files_are_deterministic(tmp_path):
    a = write_procedural("torus", tmp_path / "a")
    b = write_procedural("torus", tmp_path / "b")
    assert a.read_bytes() == b.read_bytes()
    mtime = a.stat().st_mtime_ns
    assert write_procedural("torus", tmp_path / "a") == a and a.stat().st_mtime_ns == mtime  # not rewritten


def test_default_cache_location_follows_env(tmp_path):
    e = builtin_objects(["cube_5cm"])[0]
    assert str(e.path).startswith(str(tmp_path / "cache"))  # QDGSET_CACHE set by conftest


def test_pybullet_objects(pybullet_data_dir, tmp_path):
    all_names = builtin_names()
    assert "mug" in all_names and "duck" in all_names
    assert sum(n.startswith("random_") for n in all_names) == 1000
    got = builtin_objects(["duck", "random_00[0-2]"], cache_dir=tmp_path)
    assert names(got) == ["duck", "random_000", "random_001", "random_002"]
    assert all(e.path.suffix == ".urdf" and e.mass is None for e in got)
    for e in got:
        mesh, _ = e.load()
        assert 0.02 < max(mesh.extents) < 0.3
    assert len(builtin_objects(cache_dir=tmp_path)) == len(PROCEDURAL) + 2 + 1000
    assert names(iter_source("builtin", names=["mug"])) == ["mug"]


def test_unknown_builtin_name():
    with pytest.raises(ConfigError, match="unknown built-in object 'teapot'"):
        builtin_objects(["teapot"])
    with pytest.raises(ConfigError, match="no built-in object matches"):
        builtin_objects(["zzz*"])
