"""Loading, checks and repairs: every format, the malformed corpus, units, face limits, URDFs."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import trimesh

from qdgset.errors import MeshError, QdgsetError
from qdgset.objects import load as load_mod
from qdgset.objects.formats import estimate_face_count
from qdgset.objects.load import (
    MeshReport,
    check_mesh,
    load_mesh,
    load_object_mesh,
)
from qdgset.objects.urdf import load_urdf_mesh, resolve_urdf_path
from qdgset.objects.repair import repair_mesh

# ------------------------------------------------------------------------------------------------
# formats


@pytest.mark.parametrize("ext", ["obj", "stl", "ply", "off", "glb", "gltf"])
def test_each_format_loads_the_same_box(tmp_path, box, ext):
    path = tmp_path / f"box.{ext}"
    if ext in ("glb", "gltf"):
        data = trimesh.Scene(box).export(file_type=ext)
        if isinstance(data, dict):  # gltf: a dict of files, the .gltf plus its buffers
            for name, blob in data.items():
                (tmp_path / ("box.gltf" if name.endswith(".gltf") else name)).write_bytes(blob)
        else:
            path.write_bytes(data)
    else:
        box.export(path)
    mesh, rep = load_object_mesh(path)
    assert isinstance(mesh, trimesh.Trimesh) and isinstance(rep, MeshReport)
    assert len(mesh.faces) == 12
    assert mesh.is_watertight
    np.testing.assert_allclose(mesh.bounds, box.bounds, atol=1e-6)
    assert mesh.volume == pytest.approx(box.volume, rel=1e-5)
    assert rep.format == ext and rep.faces == 12 and rep.watertight
    assert load_mesh(path).faces.shape == (12, 3)


def test_scene_with_transforms_is_flattened(tmp_path, box):
    scene = trimesh.Scene()
    scene.add_geometry(box, transform=trimesh.transformations.translation_matrix((0.1, 0, 0)))
    scene.add_geometry(trimesh.creation.icosphere(radius=0.02))
    path = tmp_path / "scene.glb"
    path.write_bytes(scene.export(file_type="glb"))
    mesh, _ = load_object_mesh(path)
    assert len(mesh.faces) == 12 + len(trimesh.creation.icosphere().faces)
    assert mesh.bounds[1, 0] == pytest.approx(box.bounds[1, 0] + 0.1, abs=1e-6)


def test_stl_soup_is_merged_and_recorded(tmp_path, box):
    path = tmp_path / "box.stl"
    box.export(path)
    mesh, rep = load_object_mesh(path)
    assert rep.vertices_in == 36 and len(mesh.vertices) == 8
    assert rep.merged_vertices == 28
    d = rep.to_dict()
    json.dumps(d)  # JSON-ready
    for key in ("merged_vertices", "removed_faces", "fixed_winding", "filled_holes", "units_converted"):
        assert key in d


def test_repair_false_leaves_the_mesh_as_read(tmp_path, box):
    path = tmp_path / "box.stl"
    box.export(path)
    mesh, rep = load_object_mesh(path, repair=False)
    assert len(mesh.vertices) == 36 and not rep.repaired and rep.merged_vertices == 0


# ------------------------------------------------------------------------------------------------
# the malformed corpus: each ends in a clear MeshError or a recorded repair

ERRORS = {
    "truncated.stl": "truncated",
    "truncated_ascii.stl": "no triangles",
    "truncated.ply": "not a readable PLY",
    "truncated.glb": "truncated GLB",
    "garbage.stl": "truncated or corrupt binary STL",
    "garbage.obj": "binary data",
    "garbage.ply": "not a PLY file",
    "garbage.off": "binary data",
    "garbage.glb": "not a GLB file",
    "garbage.gltf": "binary data",
    "empty.obj": "empty file",
    "notes.txt": "unsupported file type '.txt'",
    "prose.obj": "no triangles",
    "nan.obj": "NaN or infinite",
    "inf.obj": "NaN or infinite",
    "bad_index.obj": "not a readable OBJ",
    "flat.stl": "flat or degenerate",
    "tiny.stl": "zero volume",
    "millimetres.stl": "millimetres",
    "points.ply": "point cloud",
}


@pytest.mark.parametrize("name", sorted(ERRORS))
def test_malformed_file_gives_one_clear_mesh_error(corpus, name):
    path = corpus[name]
    with pytest.raises(MeshError) as info:
        load_object_mesh(path)
    msg = str(info.value)
    assert ERRORS[name] in msg
    assert str(path) in msg  # names the file
    assert "\n" not in msg  # one line
    assert isinstance(info.value, QdgsetError)


def test_inverted_mesh_is_flipped_and_recorded(corpus, box):
    mesh, rep = load_object_mesh(corpus["inverted.stl"])
    assert rep.repair.inverted and rep.fixed_winding
    assert mesh.volume == pytest.approx(box.volume, rel=1e-5)


def test_mixed_winding_is_made_consistent(corpus, box):
    raw = trimesh.load(corpus["mixed_winding.obj"], process=False)
    assert not raw.is_winding_consistent
    mesh, rep = load_object_mesh(corpus["mixed_winding.obj"])
    assert rep.repair.fixed_winding and rep.repair.flipped_faces == 3
    assert mesh.is_winding_consistent and mesh.volume == pytest.approx(box.volume, rel=1e-6)


def test_small_hole_is_filled(corpus, box):
    mesh, rep = load_object_mesh(corpus["hole.obj"])
    assert rep.filled_holes and rep.repair.added_faces == 1
    assert mesh.is_watertight and mesh.volume == pytest.approx(box.volume, rel=1e-6)
    mesh2, rep2 = load_object_mesh(corpus["hole.obj"], fill_holes=False)
    assert not rep2.filled_holes and not mesh2.is_watertight and rep2.boundary_edges == 3


def test_duplicate_and_degenerate_faces_are_removed(corpus):
    mesh, rep = load_object_mesh(corpus["duplicates.obj"])
    assert rep.repair.removed_duplicate_faces == 3 and rep.repair.removed_degenerate_faces == 1
    assert rep.removed_faces == 4 and len(mesh.faces) == 12 and mesh.is_watertight


def test_non_manifold_mesh_loads_with_a_warning(corpus):
    mesh, rep = load_object_mesh(corpus["non_manifold.obj"])
    assert rep.non_manifold_edges == 1
    assert any("non-manifold" in w for w in rep.warnings)
    assert not rep.watertight


def test_millimetres_convert_with_units(corpus):
    for units in ("mm", "auto"):
        mesh, rep = load_object_mesh(corpus["millimetres.stl"], units=units)
        np.testing.assert_allclose(sorted(mesh.extents), [0.05, 0.06, 0.07], rtol=1e-6)
        assert rep.units_converted == "mm->m" and rep.scale == pytest.approx(0.001)


def test_auto_units_leave_metre_files_alone(tmp_path, box):
    box.export(tmp_path / "b.stl")
    _, rep = load_object_mesh(tmp_path / "b.stl", units="auto")
    assert rep.units_converted is None and rep.scale == 1.0


def test_explicit_scale_and_unknown_units(tmp_path, box):
    box.export(tmp_path / "b.stl")
    mesh, rep = load_object_mesh(tmp_path / "b.stl", scale=2.0)
    np.testing.assert_allclose(mesh.extents, 2 * box.extents, rtol=1e-6)
    with pytest.raises(MeshError, match="unknown units"):
        load_object_mesh(tmp_path / "b.stl", units="furlongs")


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(MeshError, match="no such file"):
        load_object_mesh(tmp_path / "nope.obj")
    with pytest.raises(MeshError, match="is a directory"):
        load_object_mesh(tmp_path)


def test_file_size_limit(tmp_path, box):
    box.export(tmp_path / "b.stl")
    with pytest.raises(MeshError, match="MB limit"):
        load_mesh(tmp_path / "b.stl", max_file_bytes=100)


# ------------------------------------------------------------------------------------------------
# face limits, refused before parsing


def _forbid_parsing(monkeypatch):
    def boom(*a, **k):
        raise AssertionError("trimesh.load called: the face limit should have refused the file first")

    monkeypatch.setattr(load_mod.trimesh, "load", boom)


def test_two_million_face_stl_is_refused_before_parsing(huge_stl, monkeypatch):
    _forbid_parsing(monkeypatch)
    assert estimate_face_count(huge_stl) == 2_000_000
    with pytest.raises(MeshError, match=r"2,000,000 faces, above the limit of 1,000,000; refused before loading"):
        load_object_mesh(huge_stl)
    with pytest.raises(MeshError, match="2,000,000 faces"):
        load_mesh(huge_stl)


def test_in_memory_mesh_over_the_limit_is_refused_first():
    faces = np.zeros((2_000_000, 3), dtype=np.int64)
    mesh = trimesh.Trimesh(np.zeros((3, 3)), faces, process=False)
    with pytest.raises(MeshError, match="above the limit"):
        check_mesh(mesh, name="big", max_faces=1_000_000)


@pytest.mark.parametrize("ext", ["obj", "ply", "off", "glb", "gltf"])
def test_header_face_count_refuses_other_formats(tmp_path, monkeypatch, ext):
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.05)  # 320 faces
    path = tmp_path / f"s.{ext}"
    data = sphere.export(file_type=ext)
    if isinstance(data, dict):
        for name, blob in data.items():
            (tmp_path / (path.name if name.endswith(".gltf") else name)).write_bytes(blob)
    else:
        path.write_bytes(data if isinstance(data, bytes) else data.encode())
    assert estimate_face_count(path) == 320
    _forbid_parsing(monkeypatch)
    with pytest.raises(MeshError, match="refused before loading"):
        load_object_mesh(path, max_faces=100)


def test_binary_stl_with_trailing_bytes_still_loads(tmp_path, box):
    data = trimesh.exchange.stl.export_stl(box) + b"\0" * 10
    (tmp_path / "pad.stl").write_bytes(data)
    mesh, _ = load_object_mesh(tmp_path / "pad.stl")
    assert len(mesh.faces) == 12


def test_binary_stl_announcing_zero_triangles(tmp_path):
    (tmp_path / "zero.stl").write_bytes(b"\0" * 80 + struct.pack("<I", 0))
    with pytest.raises(MeshError, match="no triangles"):
        load_object_mesh(tmp_path / "zero.stl")


def test_check_mesh_keeps_its_signature(box):
    check_mesh(box, name="box", max_faces=100)
    big = box.copy()
    big.apply_scale(100)
    with pytest.raises(MeshError, match="millimetres"):
        check_mesh(big, name="big")
    check_mesh(big, name="big", max_extent=None)


def test_repair_does_not_modify_its_input(corpus):
    raw = trimesh.load(corpus["inverted.stl"], process=False)
    before = raw.faces.copy()
    repair_mesh(raw)
    np.testing.assert_array_equal(raw.faces, before)


# ------------------------------------------------------------------------------------------------
# URDF


def test_pybullet_mug_urdf_uses_the_collision_mesh(pybullet_data_dir):
    path = pybullet_data_dir / "objects" / "mug.urdf"
    mesh, rep = load_object_mesh(path)
    assert rep.format == "urdf"
    assert rep.extra["geometry"] == "collision"
    assert rep.extra["meshes"][0].endswith("mug_col.obj")
    assert rep.extra["mass_kg"] == pytest.approx(1.0)
    np.testing.assert_allclose(mesh.extents, [0.082, 0.1216, 0.1], atol=1e-3)
    # mug_col.obj is six touching convex pieces: merging would fuse them into non-manifold walls
    assert rep.watertight and rep.repair.separate_bodies and rep.non_manifold_edges == 0
    visual, vrep = load_object_mesh(path, prefer="visual")
    assert vrep.extra["meshes"][0].endswith("mug.obj") and not vrep.watertight


def test_random_urdf_applies_its_scale(pybullet_data_dir):
    path = pybullet_data_dir / "random_urdfs" / "000" / "000.urdf"
    mesh, rep = load_object_mesh(path)
    raw = trimesh.load(pybullet_data_dir / "random_urdfs" / "000" / "000.obj", force="mesh", process=False)
    np.testing.assert_allclose(mesh.extents, raw.extents * 0.015, rtol=1e-6)
    assert 0.02 < max(mesh.extents) < 0.3 and mesh.is_watertight and mesh.volume > 0


def test_duck_urdf_scale(pybullet_data_dir):
    mesh, _ = load_object_mesh(pybullet_data_dir / "duck_vhacd.urdf")
    raw = trimesh.load(pybullet_data_dir / "duck_vhacd.obj", force="mesh", process=False)
    np.testing.assert_allclose(mesh.extents, raw.extents * 0.05, rtol=1e-6)


def _write_urdf(path, body: str):
    path.write_text(f'<?xml version="1.0"?>\n<robot name="t">\n{body}\n</robot>\n')


def test_urdf_origin_scale_package_paths_and_joints(tmp_path, box):
    pkg = tmp_path / "my_pkg"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "urdf").mkdir()
    unit = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    unit.export(pkg / "meshes" / "unit.stl")
    _write_urdf(
        pkg / "urdf" / "obj.urdf",
        """
  <link name="base">
    <visual><geometry><sphere radius="0.5"/></geometry></visual>
    <collision>
      <origin xyz="0.1 0 0" rpy="0 0 1.5707963267948966"/>
      <geometry><mesh filename="package://my_pkg/meshes/unit.stl" scale="0.02 0.04 0.06"/></geometry>
    </collision>
  </link>
  <link name="handle">
    <collision><geometry><box size="0.01 0.01 0.01"/></geometry></collision>
  </link>
  <joint name="j" type="fixed">
    <parent link="base"/><child link="handle"/>
    <origin xyz="0 0 0.2"/>
  </joint>""",
    )
    mesh, info = load_urdf_mesh(pkg / "urdf" / "obj.urdf")
    assert info["geometry"] == "collision" and info["parts"] == 2
    assert resolve_urdf_path("package://my_pkg/meshes/unit.stl", pkg / "urdf" / "obj.urdf") == pkg / "meshes" / "unit.stl"
    # the mesh: 0.02 x 0.04 x 0.06 rotated 90° about z, centred at x = 0.1; the box at z = 0.2
    bounds = mesh.bounds
    # mesh: x in [0.08, 0.12], y in [-0.01, 0.01], z in [-0.03, 0.03]; box: ±0.005 about (0, 0, 0.2)
    np.testing.assert_allclose(bounds[0], [-0.005, -0.01, -0.03], atol=1e-9)
    np.testing.assert_allclose(bounds[1], [0.12, 0.01, 0.205], atol=1e-9)
    np.testing.assert_allclose(mesh.vertices[mesh.vertices[:, 2] < 0.1][:, 0].min(), 0.08, atol=1e-9)
    # the visual geometry is used only when asked for
    vis, vinfo = load_urdf_mesh(pkg / "urdf" / "obj.urdf", prefer="visual")
    assert vinfo["geometry"] == "collision+visual"  # the handle has no visual: its collision box is used
    assert vis.extents[0] == pytest.approx(1.0, abs=0.01)  # the 0.5 m radius sphere


def test_urdf_errors(tmp_path):
    (tmp_path / "broken.urdf").write_text("<robot><link name='a'>")
    with pytest.raises(MeshError, match="not valid URDF XML"):
        load_object_mesh(tmp_path / "broken.urdf")
    _write_urdf(tmp_path / "missing.urdf", '<link name="a"><collision><geometry><mesh filename="nope.obj"/></geometry></collision></link>')
    with pytest.raises(MeshError, match="'nope.obj' not found"):
        load_object_mesh(tmp_path / "missing.urdf")
    _write_urdf(tmp_path / "nogeom.urdf", '<link name="a"/>')
    with pytest.raises(MeshError, match="no collision or visual geometry"):
        load_object_mesh(tmp_path / "nogeom.urdf")
    (tmp_path / "other.urdf").write_text("<sdf/>")
    with pytest.raises(MeshError, match="not a URDF"):
        load_object_mesh(tmp_path / "other.urdf")


def test_urdf_mesh_in_millimetres_is_caught(tmp_path):
    trimesh.creation.box(extents=(50, 50, 50)).export(tmp_path / "mm.stl")
    _write_urdf(tmp_path / "mm.urdf", '<link name="a"><collision><geometry><mesh filename="mm.stl"/></geometry></collision></link>')
    with pytest.raises(MeshError, match="millimetres"):
        load_object_mesh(tmp_path / "mm.urdf")
    _write_urdf(
        tmp_path / "mm_scaled.urdf",
        '<link name="a"><collision><geometry><mesh filename="mm.stl" scale="0.001 0.001 0.001"/></geometry></collision></link>',
    )
    mesh, _ = load_object_mesh(tmp_path / "mm_scaled.urdf")
    np.testing.assert_allclose(mesh.extents, [0.05] * 3, rtol=1e-6)


def test_urdf_mirror_scale_keeps_faces_outward(tmp_path, box):
    box.export(tmp_path / "b.obj")
    _write_urdf(tmp_path / "m.urdf", '<link name="a"><collision><geometry><mesh filename="b.obj" scale="-1 1 1"/></geometry></collision></link>')
    mesh, _ = load_object_mesh(tmp_path / "m.urdf")
    assert mesh.volume == pytest.approx(box.volume, rel=1e-6)
