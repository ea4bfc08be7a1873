"""qdgset.bench.objects: the YCB folder lookup and masses, and a ``--objects`` list, shared by the benches."""

from __future__ import annotations

import json

import pytest

from qdgset.bench.objects import YCB_KEYS, resolve_objects, ycb_masses, ycb_objects
from qdgset.errors import ConfigError


@pytest.fixture
def fake_shared(tmp_path, monkeypatch):
    ycb = tmp_path / "objects" / "ycb"
    ycb.mkdir(parents=True)
    (ycb / "objects.json").write_text(json.dumps({"objects": {"025_mug": {"mass_kg": 0.118}, "024_bowl": {"mass_kg": 0.147}}}))
    (ycb / "025_mug.stl").write_text("solid x\nendsolid x\n")  # the bowl has a mass but no scan
    monkeypatch.setenv("QDGSET_SHARED", str(tmp_path))
    return ycb


def test_ycb_objects_lists_what_the_folder_holds(fake_shared):
    logged = []
    assert ycb_masses() == {"025_mug": 0.118, "024_bowl": 0.147}
    got = ycb_objects(["ycb_bowl", "ycb_mug", "box"], log=logged.append)
    assert got == [("ycb_mug", str(fake_shared / "025_mug.stl"), 0.118)]
    assert logged == [f"skipping ycb_bowl: YCB objects not found at {fake_shared} (set QDGSET_SHARED)"]


def test_no_ycb_folder_skips_every_ycb_object(tmp_path, monkeypatch):
    monkeypatch.setenv("QDGSET_SHARED", str(tmp_path / "absent"))
    logged = []
    assert ycb_masses() == {}
    assert ycb_objects(list(YCB_KEYS), log=logged.append) == []
    assert len(logged) == len(YCB_KEYS)


def test_resolve_objects_keeps_order_builtins_and_paths(fake_shared, tmp_path):
    mesh = tmp_path / "thing.obj"
    mesh.write_text("v 0 0 0\n")
    got = resolve_objects(
        ["box", "ycb_mug", f"{mesh}@0.25", str(mesh)],
        builtin=lambda n: ("BOX", 0.15) if n == "box" else None, unknown_mass=-1.0, log=lambda m: None,
    )
    assert got == [("box", "BOX", 0.15), ("ycb_mug", str(fake_shared / "025_mug.stl"), 0.118),
                   ("thing", str(mesh), 0.25), ("thing", str(mesh), -1.0)]
    with pytest.raises(ConfigError, match="neither a known object"):
        resolve_objects(["no_such_thing"], log=lambda m: None)


def test_bench_objects_groups(fake_shared, tmp_path):
    import math

    from qdgset.bench.objects import bench_objects

    logged = []
    got = bench_objects(["ycb", "builtin:cube_5cm", "acronym", "ycb_mug"], acronym=tmp_path / "no_acronym", log=logged.append)
    names = [g[0] for g in got]
    assert names == ["ycb_mug", "builtin_cube_5cm"]  # no repeats; the bowl has no scan, no ACRONYM folder
    assert math.isnan(got[1][2]) and got[1][1].endswith("cube_5cm.obj")
    assert any("no ACRONYM folder" in m for m in logged)


def test_acronym_objects_are_scaled_to_metres():
    import numpy as np

    from qdgset.bench.objects import ACRONYM_OBJECTS, acronym_dir, acronym_object, bench_objects

    if not (acronym_dir() / "grasps").is_dir():
        pytest.skip("needs ../shared/acronym (the ACRONYM calibration set)")
    got = bench_objects(["acronym"], log=lambda m: None)
    assert len(got) == len(ACRONYM_OBJECTS) == 6
    for name, mesh, mass in got:
        ext = np.ptp(np.asarray(mesh.vertices), axis=0)
        assert 0.01 < ext.max() < 0.5, name  # metres, not the model's units
        assert 0 < mass < 1.0
    with pytest.raises(ConfigError, match="no grasp file"):
        acronym_object("NoSuchCategory_")
