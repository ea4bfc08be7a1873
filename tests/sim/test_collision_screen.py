"""The vectorised penetration pre-screen never changes a label of the exact MuJoCo query."""

from __future__ import annotations

import numpy as np
import trimesh

from qdgset.cli.evaluate import demo_poses
from qdgset.objects.prepare import prepare_object
from qdgset.sim.trial import Evaluator, object_qpos


def test_screen_agrees_with_exact_query_on_a_concave_object():
    a = trimesh.creation.box(extents=[0.08, 0.02, 0.03])
    b = trimesh.creation.box(extents=[0.02, 0.08, 0.03])
    b.apply_translation([-0.03, 0.03, 0.0])
    mesh = trimesh.boolean.union([a, b], engine="manifold")
    ev = Evaluator(prepare_object(mesh, mass=0.1))
    rng = np.random.default_rng(4)
    poses = np.concatenate([demo_poses(mesh, 600, rng), demo_poses(mesh, 100, rng)])
    poses[600:, :3, 3] += rng.normal(0, 0.3, (100, 3))  # some far away
    exact = ev._penetrates(object_qpos(poses))
    free, pen = ev.screen.screen(poses)
    assert not np.any(pen & ~exact), "screen called a pose penetrating that MuJoCo finds free"
    assert not np.any(free & exact), "screen called a pose free that MuJoCo finds penetrating"
    assert pen.sum() > 50 and free.sum() > 10  # it does decide many poses
    np.testing.assert_array_equal(ev.collides(poses), exact)


def test_unreachable_poses_really_close_on_air():
    """Poses skipped as 'outside the swept volume' are not touched when simulated anyway."""
    mesh = trimesh.creation.box(extents=[0.05, 0.06, 0.07])
    ev = Evaluator(prepare_object(mesh, mass=0.1))
    rng = np.random.default_rng(9)
    poses = demo_poses(mesh, 400, rng)
    poses[:, :3, 3] += rng.normal(0, 0.03, (400, 3))
    q = object_qpos(poses)
    pen, reach = ev._query(q, poses)
    skipped = np.flatnonzero(~pen & ~reach)
    assert len(skipped) > 20
    touched, *_ = ev._run_stages(ev._states_for(q[skipped]))
    assert not touched.any()


def test_screen_agrees_on_a_finely_tessellated_sphere():
    """A round scan's hull has thousands of faces; the screen bounds it by the hull of a subset of
    its vertices (inside the part), which must stay exact and still decide poses."""
    from qdgset.sim.collision import _inner_vertices

    mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.033)
    sub = _inner_vertices(mesh.vertices, 128)
    assert len(sub) == 128
    inside = trimesh.convex.convex_hull(sub).vertices
    assert np.all(mesh.nearest.signed_distance(inside) >= -1e-9)  # the subset's hull lies inside the sphere
    ev = Evaluator(prepare_object(mesh, mass=0.06))
    rng = np.random.default_rng(5)
    poses = demo_poses(mesh, 800, rng)
    exact = ev._penetrates(object_qpos(poses))
    free, pen = ev.screen.screen(poses)
    assert not np.any(pen & ~exact) and not np.any(free & exact)
    assert pen.sum() > 0.2 * exact.sum()
    np.testing.assert_array_equal(ev.collides(poses), exact)


def test_finger_clearance_measures_the_open_fingers_gap_to_the_object():
    from qdgset.grippers.spec import panda_spec

    box = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    ev = Evaluator(prepare_object(box, mass=0.1))
    gs = panda_spec()
    centred = gs.grasp_pose(np.zeros(3), np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]))
    shifted = gs.grasp_pose(np.array([0.01, 0.0, 0.0]), np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]))
    c = ev.finger_clearance(np.stack([centred, shifted]))
    half_gap = 0.5 * gs.max_opening - 0.025
    assert abs(c[0, 0] - c[0, 1]) < 1e-6 and abs(c[0, 0] - half_gap) < 5e-4  # pads' hull, not a plane
    np.testing.assert_allclose(np.sort(c[1]), [c[0, 0] - 0.01, c[0, 0] + 0.01], atol=1e-4)
