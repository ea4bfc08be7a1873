"""Camera views in datasets: rendered by `generate` ([observations]) resumably, added by
`qdgset render DATASET` without touching grasps, carried by subset and export, and a view's grasps
recovered in its camera frame."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from qdgset.cli import main
from qdgset.dataset.catalog import open_catalog
from qdgset.dataset.graspfile import file_sha256, read_grasp_file
from qdgset.dataset.views import load_view, read_views
from qdgset.pipeline.config import parse_config
from qdgset.pipeline.runner import generate

OBS = {"views": 3, "width": 120, "height": 90, "points": 32}


def _generate(out: Path, **kw) -> dict:
    cfg = parse_config({"budget": 150, "batch_size": 75, "dr_trials": 1, "protocol": "qdg-shake-fast",
                        "augmentation": {"count": 1}, "sources": [{"kind": "builtin", "options": {"names": "cube_5cm"}}],
                        **kw})
    return generate(cfg, out, workers=0, progress=False, quiet=True, report=False)


def _shas(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): file_sha256(p) for p in sorted(root.rglob("*.h5"))}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("views") / "ds"
    _generate(out, observations=OBS)
    return out


def test_generate_renders_and_records_the_views(dataset):
    with open_catalog(dataset) as cat:
        recs = cat.objects(status="done")
    assert len(recs) == 2
    for rec in recs:
        assert rec.views_file == f"views/{rec.name}.h5" and rec.views == 3
        assert file_sha256(dataset / rec.views_file) == rec.views_sha256
        v = read_views(dataset / rec.views_file)
        assert len(v) == 3 and v.depth.shape == (3, 90, 120) and v.sample.shape == (3, 32)
        assert v.settings.seed == 0  # the job's seed


def test_a_views_grasps_are_recovered_in_its_camera_frame(dataset):
    for k in range(2):
        for v in range(3):
            s = load_view(dataset, k, v)
            g = read_grasp_file(dataset / "grasps" / f"{s['name']}.h5")
            rob = np.flatnonzero(g.robust)
            assert len(rob)
            T = s["T_object_camera"]
            pad = g.transforms[rob][:, :3, 3] + g.transforms[rob][:, :3, 2] * 0.1034  # Panda pad centre
            p_cam = (pad - T[:3, 3]) @ T[:3, :3]
            uv = (s["K"] @ (p_cam / p_cam[:, 2:3]).T).T[:, :2]
            seen = (p_cam[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < 120) & (uv[:, 1] >= 0) & (uv[:, 1] < 90)
            assert seen.any()
            G = s["grasps_camera"][rob][seen]
            assert np.abs(T[None] @ G - g.transforms[rob][seen]).max() < 1e-9
            assert np.allclose(G[:, :3, 3] + G[:, :3, 2] * 0.1034, p_cam[seen], atol=1e-9)
            assert np.allclose(s["points_object"], s["points_camera"] @ T[:3, :3].T + T[:3, 3])
            assert set(s["labels"]) >= {"valid", "success", "robust", "quality"}


def test_a_killed_run_renders_only_the_missing_views(tmp_path):
    out = tmp_path / "ds"
    _generate(out, observations=OBS)
    before = _shas(out)
    first = read_views(out / "views" / "cube_5cm.h5")
    (out / "views" / "cube_5cm.h5").unlink()
    with open_catalog(out) as cat:  # as if the driver died before recording the object
        cat.update("cube_5cm", status="running", views_file=None, views=None, views_sha256=None)
    _generate(out, observations=OBS)
    after = _shas(out)
    assert after["grasps/cube_5cm.h5"] == before["grasps/cube_5cm.h5"]
    again = read_views(out / "views" / "cube_5cm.h5")
    assert np.array_equal(again.depth, first.depth) and np.array_equal(again.points, first.points)
    assert after["views/cube_5cm_aug000.h5"] == before["views/cube_5cm_aug000.h5"]  # not rendered again
    with open_catalog(out) as cat:
        assert cat.get("cube_5cm").views == 3


def test_render_adds_views_to_a_dataset_without_touching_its_grasps(tmp_path, capsys):
    out = tmp_path / "ds"
    _generate(out)
    grasps = {k: v for k, v in _shas(out).items() if k.startswith("grasps/")}
    # a render that cannot see the objects fails with one line and changes nothing
    assert main(["render", str(out), "--views", "2", "--width", "64", "--height", "48", "--distance", "500", "500"]) == 2
    assert "no view sees the object" in capsys.readouterr().err
    assert not (out / "views").exists() or not any((out / "views").iterdir())
    assert main(["render", str(out), "--views", "2", "--width", "64", "--height", "48"]) == 0
    assert {k: v for k, v in _shas(out).items() if k.startswith("grasps/")} == grasps
    with open_catalog(out) as cat:
        assert all(r.views == 2 for r in cat.objects(status="done"))
    assert main(["render", str(out)]) == 0 and "every done object has views" in capsys.readouterr().out
    for bad in (["--views", "0"], ["--fov", "180"], ["--width", "0"], ["--intrinsics", "1,2,3"]):
        assert main(["render", str(out), "--force", *bad]) == 2
    assert {k: v for k, v in _shas(out).items() if k.startswith("grasps/")} == grasps


def test_subset_and_export_carry_the_views(dataset, tmp_path):
    assert main(["subset", str(dataset), "--out", str(tmp_path / "sub")]) == 0
    assert sorted(p.name for p in (tmp_path / "sub" / "views").iterdir()) == ["cube_5cm.h5", "cube_5cm_aug000.h5"]
    assert load_view(tmp_path / "sub", "cube_5cm", 2)["points_camera"].shape[1] == 3
    assert main(["export", str(dataset), "--format", "acronym", "--out", str(tmp_path / "acr")]) == 0
    index = json.loads((tmp_path / "acr" / "index.json").read_text())
    assert all((tmp_path / "acr" / o["views"]).is_file() for o in index["objects"])
    pytest.importorskip("zarr")
    import zarr

    assert main(["export", str(dataset), "--format", "zarr", "--out", str(tmp_path / "z")]) == 0
    g = zarr.open_group(str(tmp_path / "z" / "grasps.zarr"), mode="r")
    assert g["views"]["T_object_camera"].shape == (6, 4, 4) and g["views"]["depth"].shape == (6, 90, 120)
    off = g["views"]["point_offsets"][:]
    assert off[-1] == g["views"]["points"].shape[0]


def test_a_mesh_and_a_grasp_file_render_to_views_files(dataset, tmp_path, capsys):
    mesh = dataset / "meshes" / "cube_5cm.obj"
    assert main(["render", str(mesh), "--views", "2", "--width", "64", "--height", "48"]) == 2  # --out needed
    assert main(["render", str(mesh), "--views", "2", "--width", "64", "--height", "48", "--out", str(tmp_path / "m.h5")]) == 0
    assert len(read_views(tmp_path / "m.h5")) == 2
    assert main(["render", str(dataset / "grasps" / "cube_5cm.h5"), "--views", "2", "--width", "64", "--height", "48",
                 "--out", str(tmp_path / "gv.h5")]) == 0
    assert main(["render", str(tmp_path / "missing.stl"), "--out", str(tmp_path / "x.h5")]) == 2
    (tmp_path / "bad.stl").write_text("solid x\nfacet garbage\n")
    assert main(["render", str(tmp_path / "bad.stl"), "--out", str(tmp_path / "x.h5")]) == 2
    assert "bad.stl" in capsys.readouterr().err and not (tmp_path / "x.h5").exists()
