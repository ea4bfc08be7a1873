"""KIT's VRML (.wrl) models and ShapeNetSem's up/front alignment, on files the tests write."""

from __future__ import annotations

import gzip

import numpy as np
import pytest
import trimesh

from qdgset.errors import MeshError
from qdgset.objects.load import load_object_mesh
from qdgset.objects.sources import alignment_rotation, iter_source
from qdgset.objects.vrml import parse_vrml


def vrml_box(extents, *, version: int = 2) -> str:
    """A closed box as a VRML IndexedFaceSet, with comments and commas."""
    b = trimesh.creation.box(extents=extents)
    pts = ",\n".join(f"{x:.6f} {y:.6f} {z:.6f}" for x, y, z in b.vertices)
    faces = [list(t) for t in b.faces]
    idx = ", ".join(" ".join(str(i) for i in f) + " -1" for f in faces)
    if version == 1:
        return f"#VRML V1.0 ascii\n# a box\nSeparator {{\n Coordinate3 {{ point [ {pts} ] }}\n IndexedFaceSet {{ coordIndex [ {idx} ] }}\n}}\n"
    return (f"#VRML V2.0 utf8\n# exported box\nShape {{ appearance Appearance {{ material Material {{ }} }}\n"
            f" geometry IndexedFaceSet {{\n  coord Coordinate {{ point [ {pts} ] }} # points\n"
            f"  coordIndex [ {idx} ]\n }}\n}}\n")


@pytest.mark.parametrize("version", [1, 2])
def test_vrml_triangles_load_as_a_closed_mesh(tmp_path, version):
    p = tmp_path / "box.wrl"
    p.write_text(vrml_box((0.04, 0.05, 0.06), version=version))
    mesh, rep = load_object_mesh(p)
    np.testing.assert_allclose(sorted(mesh.extents), [0.04, 0.05, 0.06], rtol=1e-6)
    assert mesh.is_watertight and mesh.volume == pytest.approx(0.04 * 0.05 * 0.06, rel=1e-6)


def test_vrml_polygons_are_fanned_into_triangles():
    text = "#VRML V2.0 utf8\nShape { geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0, 1 0 0, 1 1 0, 0 1 0 ] }\n coordIndex [ 0, 1, 2, 3, -1 ] } }"
    v, f = parse_vrml(text)
    assert v.shape == (4, 3) and f.tolist() == [[0, 1, 2], [0, 2, 3]]


def test_vrml_several_shapes_are_merged_and_gzip_is_read(tmp_path):
    one = "Shape { geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0, 1 0 0, 0 1 0 ] } coordIndex [ 0 1 2 -1 ] } }"
    two = "Shape { geometry IndexedFaceSet { coord Coordinate { point [ 0 0 1, 1 0 1, 0 1 1 ] } coordIndex [ 0 1 2 ] } }"
    v, f = parse_vrml("#VRML V2.0 utf8\n" + one + "\n" + two)
    assert len(v) == 6 and f.tolist() == [[0, 1, 2], [3, 4, 5]]  # second shape's indices offset
    p = tmp_path / "box.wrl"
    p.write_bytes(gzip.compress(vrml_box((0.03, 0.03, 0.03)).encode()))
    mesh, _ = load_object_mesh(p)
    assert mesh.is_watertight


def test_bad_vrml_files_are_mesh_errors(tmp_path):
    p = tmp_path / "bad.wrl"
    p.write_text("solid not vrml\n")
    with pytest.raises(MeshError, match="not a VRML file"):
        load_object_mesh(p)
    p.write_text("#VRML V2.0 utf8\nShape { geometry Box { size 1 1 1 } }\n")
    with pytest.raises(MeshError, match="no IndexedFaceSet"):
        load_object_mesh(p)
    p.write_text("#VRML V2.0 utf8\nShape { geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0, 1 0 0, 0 1 0 ] } coordIndex [ 0 1 7 -1 ] } }")
    with pytest.raises(MeshError, match="refers to point 7"):
        load_object_mesh(p)


def test_kit_reads_wrl_models_in_millimetres(tmp_path):
    root = tmp_path / "kit"
    (root / "Amicelli").mkdir(parents=True)
    (root / "Amicelli" / "Amicelli.wrl").write_text(vrml_box((40.0, 50.0, 60.0)))
    (root / "CoffeeBox_800.wrl").write_text(vrml_box((30.0, 30.0, 80.0)))
    got = list(iter_source("kit", root))
    assert [e.name for e in got] == ["Amicelli", "CoffeeBox"]
    mesh, rep = got[0].load()
    assert rep.units_converted == "mm->m"
    np.testing.assert_allclose(sorted(mesh.extents), [0.04, 0.05, 0.06], rtol=1e-6)


def test_alignment_rotation_takes_up_to_z_and_front_to_minus_y():
    R = np.array(alignment_rotation("0\\,1\\,0", "0\\,0\\,1"))
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(R @ [0, 0, 1], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert alignment_rotation("0,0,1", "0,-1,0") is None  # already canonical
    assert alignment_rotation("", "") is None


def test_shapenetsem_models_are_turned_upright(tmp_path):
    root = tmp_path / "ShapeNetSem"
    p = root / "models-OBJ" / "models" / "tall.obj"
    p.parent.mkdir(parents=True)
    trimesh.creation.box(extents=(2.0, 8.0, 3.0)).export(p)  # cm; its up axis is the model's +y (8 cm)
    (root / "metadata.csv").write_text(
        "fullId,category,up,front,unit,weight\n" 'wss.tall,Bottle,"0\\,1\\,0","0\\,0\\,1",0.01,0.2\n'
    )
    (e,) = iter_source("shapenetsem", root)
    assert e.extra["aligned"] is True
    mesh, _ = e.load()
    np.testing.assert_allclose(mesh.extents, [0.02, 0.03, 0.08], rtol=1e-6)  # 8 cm now along z
    (raw,) = iter_source("shapenetsem", root, align=False)
    np.testing.assert_allclose(raw.load()[0].extents, [0.02, 0.08, 0.03], rtol=1e-6)
