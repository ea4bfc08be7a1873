"""Downsampling below the paper's 300 kB (binary STL) with the shape error recorded."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from qdgset.errors import MeshError
from qdgset.objects.load import load_object_mesh
from qdgset.objects.simplify import (
    PAPER_MAX_BYTES,
    max_faces_for_bytes,
    shape_error,
    simplify_to_faces,
    simplify_to_size,
    stl_size_bytes,
)


def test_stl_size_matches_a_written_file(tmp_path, box):
    path = tmp_path / "b.stl"
    box.export(path)
    assert stl_size_bytes(box) == path.stat().st_size == 84 + 50 * 12
    assert max_faces_for_bytes(PAPER_MAX_BYTES) == 5998
    assert stl_size_bytes(max_faces_for_bytes(300_000)) <= 300_000 < stl_size_bytes(max_faces_for_bytes(300_000) + 1)


def test_small_mesh_is_left_alone(box):
    out, rep = simplify_to_size(box)
    assert not rep.simplified and rep.faces_after == 12 and rep.hausdorff == 0.0
    np.testing.assert_array_equal(out.vertices, box.vertices)
    assert out is not box


def test_dense_sphere_is_simplified_below_the_limit(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.04)  # 20,480 faces, 1 MB as STL
    assert stl_size_bytes(sphere) > PAPER_MAX_BYTES
    out, rep = simplify_to_size(sphere, samples=2000)
    assert rep.simplified and rep.bytes_after <= PAPER_MAX_BYTES
    path = tmp_path / "s.stl"
    out.export(path)
    assert path.stat().st_size == rep.bytes_after <= 300_000
    assert rep.faces_before == 20480 and rep.faces_after <= 5998
    assert rep.watertight_before and rep.watertight_after
    # a sphere decimated to ~6k faces stays within a fraction of a millimetre of itself
    assert 0 < rep.hausdorff < 1e-3 and rep.hausdorff_rel == pytest.approx(rep.hausdorff / rep.diagonal)
    assert rep.mean_distance <= rep.hausdorff
    np.testing.assert_allclose(out.bounds, sphere.bounds, atol=1e-3)  # same frame
    assert set(rep.to_dict()) >= {"hausdorff", "hausdorff_rel", "faces_after", "bytes_after"}


def test_custom_limit_and_deterministic_error():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.04)
    a, ra = simplify_to_size(sphere, max_bytes=50_000, samples=500, seed=3)
    b, rb = simplify_to_size(sphere, max_bytes=50_000, samples=500, seed=3)
    assert ra.bytes_after <= 50_000 and ra.hausdorff == rb.hausdorff
    np.testing.assert_array_equal(a.faces, b.faces)


def test_shape_error_of_a_known_offset():
    s1 = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    s2 = trimesh.creation.icosphere(subdivisions=4, radius=0.051)
    err = shape_error(s1, s2, samples=1000)
    assert err.hausdorff == pytest.approx(0.001, abs=2e-4)
    assert err.mean == pytest.approx(0.001, abs=2e-4)


def test_impossible_targets():
    with pytest.raises(MeshError):
        max_faces_for_bytes(200)
    with pytest.raises(MeshError):
        simplify_to_faces(trimesh.creation.icosphere(), 2)


@pytest.mark.ycb
def test_ycb_mesh_is_downsampled_below_300kB(ycb_dir, tmp_path):
    path = ycb_dir / "025_mug.stl"
    assert path.stat().st_size > 300_000
    mesh, _ = load_object_mesh(path)
    out, rep = simplify_to_size(mesh, samples=3000)
    assert rep.simplified and rep.faces_before > 16000
    written = tmp_path / "mug.stl"
    out.export(written)
    assert written.stat().st_size <= 300_000
    # the error is recorded and small against the 17 cm diagonal
    assert 0 < rep.hausdorff < 0.005 and rep.hausdorff_rel < 0.03
    reloaded, _ = load_object_mesh(written, fill_holes=False)
    assert len(reloaded.faces) == rep.faces_after
