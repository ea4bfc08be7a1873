"""repair_mesh on hand-made broken meshes: winding, inversion and hole filling (trimesh.repair), the
record's counts, the 3-and-4-edge hole limit, and that no vertex moves."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from qdgset.objects.repair import edge_counts, repair_mesh


def _box(offset=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=(0.05, 0.06, 0.07))
    m.apply_translation(offset)
    return m


def _flip(faces: np.ndarray, rows) -> np.ndarray:
    out = np.array(faces, dtype=np.int64)
    out[rows] = out[rows][:, ::-1]
    return out


def test_flipped_faces_count_those_that_disagree_with_the_first_face():
    box = _box()
    mesh = trimesh.Trimesh(box.vertices, _flip(box.faces, [2, 5, 9]), process=False)
    out, rec = repair_mesh(mesh)
    assert rec.fixed_winding and rec.flipped_faces == 3 and not rec.inverted
    np.testing.assert_array_equal(out.faces, box.faces)


def test_wrong_first_face_means_most_faces_flip_and_then_the_part_is_inverted():
    # face 0 keeps its (wrong) orientation in the winding step; the volume check then flips the box
    box = _box()
    mesh = trimesh.Trimesh(box.vertices, _flip(box.faces, [0]), process=False)
    out, rec = repair_mesh(mesh)
    assert rec.fixed_winding and rec.flipped_faces == len(box.faces) - 1 and rec.inverted
    assert out.is_winding_consistent and out.volume == pytest.approx(box.volume, rel=1e-9)


def test_open_patch_keeps_the_orientation_of_its_lowest_face():
    # an open 4 x 4 grid: no inside, so only the winding step applies; it must not depend on
    # which face networkx happens to start from
    k = 4
    x, y = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
    verts = 0.01 * np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    idx = np.arange((k + 1) ** 2).reshape(k + 1, k + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    grid = trimesh.Trimesh(verts, faces, process=False)
    n = len(grid.faces)
    rows = [1, 3, n - 1]
    out, rec = repair_mesh(trimesh.Trimesh(grid.vertices, _flip(grid.faces, rows), process=False), fill_holes=False)
    assert rec.flipped_faces == 3 and not rec.inverted
    np.testing.assert_array_equal(out.faces, grid.faces)
    assert out.is_winding_consistent


def test_only_the_inverted_body_of_two_is_flipped():
    a, b = _box(), _box((0.2, 0.0, 0.0))
    b.invert()
    mesh = trimesh.util.concatenate([a, b])
    out, rec = repair_mesh(mesh)
    assert rec.inverted and not rec.fixed_winding and rec.flipped_faces == 0
    bodies = out.split(only_watertight=True)
    assert len(bodies) == 2 and all(body.volume > 0 for body in bodies)
    np.testing.assert_array_equal(out.faces[: len(a.faces)], a.faces)  # the good box is untouched


def test_quad_hole_is_filled_with_two_faces():
    box = _box()
    # the two triangles of one side make a quad hole
    side = np.flatnonzero(np.isclose(box.face_normals[:, 0], 1.0))
    assert len(side) == 2
    keep = np.setdiff1d(np.arange(len(box.faces)), side)
    out, rec = repair_mesh(trimesh.Trimesh(box.vertices, box.faces[keep], process=False))
    assert rec.filled_holes and rec.added_faces == 2 and rec.watertight and rec.boundary_edges == 0
    assert out.volume == pytest.approx(box.volume, rel=1e-9)


def test_holes_of_five_or_more_edges_stay_open():
    ball = trimesh.creation.icosphere(subdivisions=1)
    # the five faces around an original icosahedron vertex (valence 5) leave a pentagonal hole
    v = int(np.flatnonzero(np.bincount(ball.faces.ravel()) == 5)[0])
    keep = ~(ball.faces == v).any(axis=1)
    mesh = trimesh.Trimesh(ball.vertices, ball.faces[keep], process=False)
    out, rec = repair_mesh(mesh)
    assert not rec.filled_holes and rec.added_faces == 0
    assert not rec.watertight and rec.boundary_edges == 5
    assert len(out.faces) == int(keep.sum())


def test_no_vertex_moves_and_the_input_is_untouched():
    box = _box((0.01, -0.02, 0.03))
    # a triangle hole, mixed winding, and the first face (which the winding step keeps) inward
    faces = _flip(box.faces[1:], [1, 4])[:, ::-1].copy()
    mesh = trimesh.Trimesh(box.vertices, faces, process=False)
    before_v, before_f = np.array(mesh.vertices), np.array(mesh.faces)
    out, rec = repair_mesh(mesh)
    assert rec.fixed_winding and rec.filled_holes and rec.added_faces == 1 and rec.inverted and rec.watertight
    np.testing.assert_array_equal(out.vertices, before_v)  # no vertex merged away, moved or added
    np.testing.assert_array_equal(mesh.vertices, before_v)
    np.testing.assert_array_equal(mesh.faces, before_f)
    assert out.volume == pytest.approx(box.volume, rel=1e-9)
    # the returned mesh carries no stale caches: a fresh mesh of its arrays says the same
    fresh = trimesh.Trimesh(np.array(out.vertices), np.array(out.faces), process=False)
    assert fresh.is_watertight and fresh.is_winding_consistent and fresh.volume == pytest.approx(out.volume)
    assert edge_counts(out) == (0, 0)


def test_fix_winding_false_leaves_orientation_alone():
    box = _box()
    box.invert()
    out, rec = repair_mesh(box, fix_winding=False)
    assert not rec.inverted and not rec.fixed_winding and out.volume < 0


def test_holes_that_share_vertices_stay_open():
    # a hexagonal bipyramid without the two faces at ring edge 0-1 and the two at ring edge 3-4:
    # two quad holes through both apexes. trimesh's cycle basis of that boundary has three quads,
    # and closing all three would leave non-manifold edges; neither hole is closed.
    k = 6
    ang = np.linspace(0, 2 * np.pi, k, endpoint=False)
    verts = np.vstack([[0, 0, 1], [0, 0, -1], np.column_stack([np.cos(ang), np.sin(ang), np.zeros(k)])]) * 0.03
    faces = np.array([f for i in range(k) for f in ([0, 2 + i, 2 + (i + 1) % k], [1, 2 + (i + 1) % k, 2 + i])])
    keep = np.setdiff1d(np.arange(len(faces)), [0, 1, 6, 7])
    out, rec = repair_mesh(trimesh.Trimesh(verts, faces[keep], process=False))
    assert not rec.filled_holes and rec.added_faces == 0
    assert rec.non_manifold_edges == 0 and rec.boundary_edges == 8 and len(out.faces) == len(keep)


def test_an_inside_out_closed_part_is_flipped_even_with_a_fin_on_an_edge():
    # the fin's face makes one box edge non-manifold; the box on its own is still closed
    box = _box()
    box.invert()
    e = box.edges_unique[0]
    verts = np.vstack([box.vertices, box.vertices[e].mean(0) + [0.03, 0.04, 0.05]])
    faces = np.vstack([box.faces, [[e[0], e[1], len(box.vertices)]]])
    out, rec = repair_mesh(trimesh.Trimesh(verts, faces, process=False))
    assert rec.inverted and rec.non_manifold_edges == 1 and not rec.watertight
    body = trimesh.Trimesh(out.vertices, out.faces[: len(box.faces)], process=False)
    assert body.volume == pytest.approx(-box.volume, rel=1e-9)  # box.volume is negative here
    np.testing.assert_array_equal(out.faces[-1], faces[-1])  # the fin is left as it was


@pytest.mark.slow
def test_winding_of_a_mesh_above_46k_faces():
    # pair keys of face indices once overflowed int32 beyond ~46,000 faces, leaving the winding
    # inconsistent; an open 160 x 160 grid (51,200 faces, shuffled) with faces flipped away from face 0
    k = 160
    x, y = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
    verts = 1e-3 * np.column_stack([x.ravel(), y.ravel(), np.sin(x.ravel() / 7.0)])
    idx = np.arange((k + 1) ** 2).reshape(k + 1, k + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    rng = np.random.default_rng(0)
    faces = faces[rng.permutation(len(faces))]  # neighbours with high indices on both sides
    rows = rng.choice(np.arange(1, len(faces)), 15_000, replace=False)
    out, rec = repair_mesh(trimesh.Trimesh(verts, _flip(faces, rows), process=False), fill_holes=False)
    assert rec.flipped_faces == 15_000 and out.is_winding_consistent
    np.testing.assert_array_equal(out.faces, faces)
