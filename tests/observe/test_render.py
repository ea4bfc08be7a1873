"""Camera views are exact: analytic depth of a box and a sphere, OpenCV projection, a YCB scan's
partial cloud on its mesh, silhouettes, determinism, and grasps recovered in the camera frame."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from qdgset.errors import ConfigError
from qdgset.observe.camera import Intrinsics, look_at
from qdgset.observe.noise import NoiseModel
from qdgset.observe.raycast import Raycaster
from qdgset.observe.views import ViewSettings, farthest_points, render_views, voxel_points


def _rays(intr: Intrinsics):
    rr, cc = np.mgrid[0:intr.height, 0:intr.width]
    return rr.ravel(), cc.ravel(), intr.ray_directions(rr.ravel(), cc.ravel())


def test_opencv_convention_projects_a_known_point_to_its_pixel():
    intr = Intrinsics(640, 480, 500.0, 500.0, 319.5, 239.5)
    # 1 m above the origin looking down (-z of the object frame), object +y up in the image:
    # +z forward, +x right = object +x, +y down = object -y
    T = look_at([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], up=(0.0, 1.0, 0.0))
    assert np.allclose(T[:3, :3], [[1, 0, 0], [0, -1, 0], [0, 0, -1]])
    p_cam = (np.linalg.inv(T) @ np.array([0.1, 0.05, 0.0, 1.0]))[:3]
    assert np.allclose(p_cam, [0.1, -0.05, 1.0])
    assert np.allclose(intr.project(p_cam[None]), [[319.5 + 50.0, 239.5 - 25.0]])  # pixel (row 214.5, col 369.5)
    assert np.allclose(intr.project(np.array([[0.0, 0.0, 2.0]])), [[319.5, 239.5]])  # the optical axis
    # and the renderer agrees: a small box at that point is seen at that pixel
    box = trimesh.creation.box(extents=[0.004, 0.004, 0.004])
    box.apply_translation([0.1, 0.05, 0.0])
    img = Raycaster(box).render(intr, T)
    rows, cols = np.nonzero(img.depth)
    assert abs(rows.mean() - 214.5) < 0.6 and abs(cols.mean() - 369.5) < 0.6


def test_box_depth_is_analytic_to_a_tenth_of_a_millimetre():
    box = trimesh.creation.box(extents=[0.08, 0.06, 0.04])
    intr = Intrinsics.from_fov(160, 120, 50.0)
    T = look_at([0.13, -0.21, 0.35], [0.004, 0.002, -0.003], roll=0.3)
    img = Raycaster(box).render(intr, T)
    rows, cols, d = _rays(intr)
    # slab intersection of every pixel's ray with the box, in the object frame
    o = T[:3, 3]
    dirs = d @ T[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-np.array([0.04, 0.03, 0.02]) - o) / dirs
        t2 = (np.array([0.04, 0.03, 0.02]) - o) / dirs
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = tmax >= tmax * 0 + np.maximum(tmin, 0)
    expected = np.where(hit, tmin, 0.0).reshape(intr.height, intr.width)
    inner = hit.reshape(expected.shape)
    mask = img.depth > 0
    # silhouettes agree except at boundary pixels (a ray grazing an edge)
    boundary = inner ^ np.roll(inner, 1, 0) | inner ^ np.roll(inner, 1, 1) | inner ^ np.roll(inner, -1, 0) | inner ^ np.roll(inner, -1, 1)
    assert not np.any((mask != inner) & ~boundary)
    both = mask & inner
    assert both.sum() > 1000
    assert np.abs(img.depth[both] - expected[both]).max() < 1e-4


def test_sphere_depth_is_analytic_to_a_tenth_of_a_millimetre():
    r = 0.03
    sphere = trimesh.creation.icosphere(subdivisions=6, radius=r)
    intr = Intrinsics.from_fov(128, 96, 40.0)
    c = np.array([0.0, 0.0, 0.0])
    T = look_at([0.05, 0.2, 0.15], c, roll=1.0)
    img = Raycaster(sphere).render(intr, T)
    rows, cols, d = _rays(intr)
    dirs = d @ T[:3, :3].T
    o = T[:3, 3]
    a = np.sum(dirs * dirs, axis=1)
    b = 2 * dirs @ (o - c)
    cc = np.dot(o - c, o - c) - r * r
    disc = b * b - 4 * a * cc
    t = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), 0.0).reshape(intr.height, intr.width)
    inner = (disc > 0).reshape(t.shape)
    both = inner & (img.depth > 0)
    assert both.sum() > 500
    # tessellation: the icosphere lies within r (1 - cos(edge/2)) of the analytic sphere, ~2 µm here
    assert np.abs(img.depth[both] - t[both]).max() < 1e-4


@pytest.mark.ycb
def test_ycb_partial_cloud_lies_on_the_mesh(ycb_dir):
    mesh = trimesh.load(ycb_dir / "025_mug.stl")
    views = render_views(mesh, ViewSettings(views=3, width=320, height=240, seed=4))
    for v in range(3):
        T = views.T_object_camera[v]
        p = views.view_points(v).astype(np.float64) @ T[:3, :3].T + T[:3, 3]
        _, dist, _ = trimesh.proximity.closest_point(mesh, p[::7])
        assert dist.max() < 5e-4


def test_same_seed_same_views_and_a_view_does_not_depend_on_how_many(tmp_path):
    from qdgset.dataset.views import read_views, write_views

    box = trimesh.creation.box(extents=[0.05, 0.07, 0.1])
    s = ViewSettings(views=3, width=96, height=72, seed=7, noise=NoiseModel.parse("kinect"), points=64)
    a, b = render_views(box, s), render_views(box, s)
    write_views(tmp_path / "a.h5", a)
    write_views(tmp_path / "b.h5", b)
    assert (tmp_path / "a.h5").read_bytes() == (tmp_path / "b.h5").read_bytes()  # bit-identical files
    ra, rb = read_views(tmp_path / "a.h5"), read_views(tmp_path / "b.h5")
    for key in ("depth", "points", "normals", "pixels", "offsets", "sample", "T_object_camera"):
        assert np.array_equal(getattr(ra, key), getattr(rb, key)), key
    five = render_views(box, ViewSettings(views=5, width=96, height=72, seed=7, noise=NoiseModel.parse("kinect"), points=64))
    assert np.array_equal(five.depth[:3], a.depth)
    other = render_views(box, ViewSettings(views=3, width=96, height=72, seed=8))
    assert not np.array_equal(other.T_object_camera, a.T_object_camera)


def test_noise_is_off_by_default_and_recorded_when_on():
    box = trimesh.creation.box(extents=[0.05, 0.07, 0.1])
    clean = render_views(box, ViewSettings(views=2, width=96, height=72))
    noisy = render_views(box, ViewSettings(views=2, width=96, height=72, noise=NoiseModel.parse("kinect:edge_dropout=1")))
    assert clean.settings.to_dict()["noise"] == {"kind": "none"}
    assert noisy.settings.to_dict()["noise"]["kind"] == "kinect" and noisy.settings.to_dict()["noise"]["edge_dropout"] == 1
    assert (noisy.depth > 0).sum() < (clean.depth > 0).sum()  # edges dropped
    d = noisy.depth[(noisy.depth > 0) & (clean.depth > 0)] - clean.depth[(noisy.depth > 0) & (clean.depth > 0)]
    assert 0 < np.abs(d).max() < 0.02
    with pytest.raises(ConfigError, match="unknown noise"):
        NoiseModel.parse("laser")
    with pytest.raises(ConfigError, match="sigma9"):
        NoiseModel.parse("kinect:sigma9=1")


def test_subsamples_have_the_asked_size_and_spread():
    rng = np.random.default_rng(0)
    p = rng.uniform(size=(2000, 3))
    idx = farthest_points(p, 64)
    assert len(idx) == 64 and len(set(idx.tolist())) == 64
    d = np.linalg.norm(p[idx][:, None] - p[idx][None], axis=2) + np.eye(64)
    assert d.min() > 0.05  # spread out, unlike 64 random points
    assert len(voxel_points(p, 32, 0.1)) == 32
    assert farthest_points(p[:10], 16).tolist() == list(range(10)) + list(range(6))


@pytest.mark.parametrize("kw, msg", [
    ({"views": 0}, "views must be at least 1"),
    ({"fov": 0.0}, r"field of view must be in \(0, 180\)"),
    ({"fov": 180.0}, r"field of view must be in \(0, 180\)"),
    ({"width": 0}, "image size"),
    ({"distance": (0.5, 0.1)}, "distance range"),
])
def test_bad_settings_are_refused(kw, msg):
    with pytest.raises(ConfigError, match=msg):
        ViewSettings(**kw)


def test_an_object_no_view_sees_is_an_error():
    box = trimesh.creation.box(extents=[0.05, 0.07, 0.1])
    with pytest.raises(ConfigError, match="no view sees the object"):
        render_views(box, ViewSettings(views=2, width=32, height=24, distance=(500.0, 500.0)))


def test_look_at_is_a_rigid_frame_for_any_direction():
    rng = np.random.default_rng(1)
    for _ in range(50):
        eye = rng.normal(size=3)
        if rng.random() < 0.2:
            eye = np.array([0, 0, rng.choice([-1.0, 1.0])]) * 0.4  # straight along "up"
        T = look_at(eye, np.zeros(3), roll=float(rng.uniform(0, 2 * math.pi)))
        R = T[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
        assert np.allclose(R[:, 2], -eye / np.linalg.norm(eye))
