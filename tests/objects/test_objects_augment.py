"""Anisotropic-scaling augmentation: definition, determinism, and the ``qdgset augment`` command."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import trimesh

from qdgset.errors import ConfigError
from qdgset.objects.augment import (
    augment_mesh,
    augment_object,
    augmentation_factors,
    augmentation_matrix,
    bbox_center,
)
from qdgset.objects.load import load_object_mesh


def test_matrix_scales_about_the_bounding_box_centre(box):
    aug = augment_mesh(box, 0, seed=7)
    c = bbox_center(box)
    np.testing.assert_allclose(c, [0.01, -0.02, 0.03], atol=1e-12)
    D = np.diag(aug.factors)
    v = np.asarray(box.vertices)
    np.testing.assert_allclose(aug.mesh.vertices, c + (v - c) @ D.T, atol=1e-12)
    homog = np.c_[v, np.ones(len(v))] @ aug.matrix.T
    np.testing.assert_allclose(homog[:, :3], aug.mesh.vertices, atol=1e-12)
    np.testing.assert_allclose(aug.matrix[3], [0, 0, 0, 1])
    np.testing.assert_allclose(aug.linear, D)
    # the centre stays put, extents scale by the factors, the volume by their product
    np.testing.assert_allclose(bbox_center(aug.mesh), c, atol=1e-12)
    np.testing.assert_allclose(aug.mesh.extents, box.extents * aug.factors, rtol=1e-12)
    assert aug.mesh.volume == pytest.approx(box.volume * np.prod(aug.factors))
    assert aug.mesh.is_watertight
    np.testing.assert_allclose(augmentation_matrix([2, 2, 2], [1, 0, 0]) @ [1, 0, 0, 1], [1, 0, 0, 1])


def test_factors_are_in_range_and_deterministic():
    f = np.array([augmentation_factors(0, k) for k in range(200)])
    assert f.min() >= 0.5 and f.max() <= 1.5 and f.std() > 0.2
    np.testing.assert_array_equal(augmentation_factors(3, 5), augmentation_factors(3, 5))
    assert not np.allclose(augmentation_factors(3, 5), augmentation_factors(4, 5))
    g = augmentation_factors(0, 0, 0.9, 1.1)
    assert np.all((g >= 0.9) & (g <= 1.1))
    assert not np.allclose(augmentation_factors(0, 0, key="mug"), augmentation_factors(0, 0, key="bowl"))


def test_augmentation_k_does_not_depend_on_how_many_are_asked(box):
    three = augment_object(box, 3, seed=11)
    ten = augment_object(box, 10, seed=11)
    for a, b in zip(three, ten):
        assert a.index == b.index
        np.testing.assert_array_equal(a.matrix, b.matrix)
        np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    later = augment_object(box, 2, seed=11, start=8)
    np.testing.assert_array_equal(later[0].matrix, ten[8].matrix)
    assert len({tuple(a.factors) for a in ten}) == 10


def test_bad_ranges_and_seeds(box):
    for lo, hi in [(0.0, 1.0), (1.5, 0.5), (-1, 1), (np.nan, 1)]:
        with pytest.raises(ConfigError):
            augment_object(box, 1, low=lo, high=hi)
    with pytest.raises(ConfigError):
        augmentation_factors(-1, 0)
    with pytest.raises(ConfigError):
        augment_object(box, -2)


def test_to_dict_is_json_ready(box):
    d = augment_mesh(box, 2, seed=1).to_dict()
    assert set(d) == {"index", "seed", "factors", "center", "matrix"}
    assert np.array(d["matrix"]).shape == (4, 4)
    json.dumps(d)


def test_cli_writes_meshes_and_matrices(tmp_path, box):
    from qdgset.cli import main

    src = tmp_path / "thing.stl"
    box.export(src)
    out = tmp_path / "aug"
    rc = main(["augment", str(src), "--n", "4", "--range", "0.8", "1.2", "--seed", "5", "--out", str(out)])
    assert rc == 0
    doc = json.loads((out / "augmentations.json").read_text())
    assert doc["seed"] == 5 and doc["range"] == [0.8, 1.2]
    recs = doc["augmentations"]
    assert [r["file"] for r in recs] == [f"thing_aug{k:03d}.obj" for k in range(4)]
    ref = augment_object(load_object_mesh(src)[0], 4, seed=5, low=0.8, high=1.2)
    for r, a in zip(recs, ref):
        M = np.array(r["matrix"])
        np.testing.assert_allclose(M, a.matrix)
        assert r["seed"] == 5 and len(r["factors"]) == 3 and len(r["center"]) == 3
        assert all(0.8 <= x <= 1.2 for x in r["factors"])
        written, _ = load_object_mesh(out / r["file"])
        np.testing.assert_allclose(written.bounds, a.mesh.bounds, atol=1e-7)
        np.testing.assert_allclose(written.extents, box.extents * np.array(r["factors"]), rtol=1e-6)


def _parser():
    from qdgset.cli import augment as cli_augment

    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command")
    cli_augment.register(sub)
    return p


def test_cli_same_seed_same_files_and_errors(tmp_path, box):
    src = tmp_path / "b.obj"
    box.export(src)
    p = _parser()
    for d in ("x", "y"):
        args = p.parse_args(["augment", str(src), "--n", "2", "--seed", "9", "--out", str(tmp_path / d), "--format", "stl"])
        assert args.func(args) == 0
    for k in range(2):
        assert (tmp_path / "x" / f"b_aug{k:03d}.stl").read_bytes() == (tmp_path / "y" / f"b_aug{k:03d}.stl").read_bytes()
    args = p.parse_args(["augment", str(src), "--n", "0", "--out", str(tmp_path / "z")])
    with pytest.raises(ConfigError, match="--n"):
        args.func(args)
    args = p.parse_args(["augment", str(src), "--n", "1", "--range", "2", "1", "--out", str(tmp_path / "z")])
    with pytest.raises(ConfigError, match="range"):
        args.func(args)


def test_cli_bad_mesh_is_one_clear_error(tmp_path, capsys):
    from qdgset.cli import main

    (tmp_path / "junk.stl").write_bytes(b"\x01" * 300)
    rc = main(["augment", str(tmp_path / "junk.stl"), "--n", "1", "--out", str(tmp_path / "o")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "junk.stl" in err and "Traceback" not in err


def test_check_mesh_and_objects_commands(tmp_path, box, capsys):
    from qdgset.cli import main

    box.export(tmp_path / "ok.stl")
    trimesh.creation.box(extents=(50, 50, 50)).export(tmp_path / "mm.stl")
    rc = main(["check-mesh", str(tmp_path / "ok.stl"), str(tmp_path / "mm.stl")])
    out = capsys.readouterr().out
    assert rc == 2 and "OK" in out and "FAIL" in out and "millimetres" in out
    assert main(["check-mesh", "--units", "auto", "--json", str(tmp_path / "mm.stl")]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["units_converted"] == "mm->m" and rec["ok"]
    assert main(["objects", "builtin", "--names", "default"]) == 0
    assert "cube_5cm" in capsys.readouterr().out
