"""The camera-view input: a depth image's points stand for the surface area they see, a dense cloud
gives a mesh's features, each pose sees one view whatever its batch, and a view model trains,
round-trips, scores a camera's cloud and refuses bad input in one line."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
import trimesh

from qdgset.cli import main
from qdgset.errors import ConfigError
from qdgset.grippers import demo_poses
from qdgset.grippers.load import load_gripper
from qdgset.grippers.panda import grasp_pose
from qdgset.learn.features import FeatureSpec, GraspFeaturizer, surface_sample, view_areas
from qdgset.learn.model import load_model
from qdgset.learn.views import grasp_features, pose_views, view_cloud, view_settings
from qdgset.observe.camera import Intrinsics, look_at
from qdgset.observe.raycast import Raycaster
from qdgset.observe.views import render_views


@pytest.mark.parametrize("tilt_deg", [0.0, 40.0])
def test_a_depth_images_points_add_up_to_the_area_they_see(tilt_deg):
    """A 10 x 10 cm plate 0.5 m in front of the camera, facing it or turned 40° away: the visible
    points' areas sum to the plate's face, 0.01 m², to the pixel grid's resolution."""
    plate = trimesh.creation.box(extents=[0.1, 0.1, 0.0005])
    t = np.radians(tilt_deg)
    eye = 0.5 * np.array([np.sin(t), 0.0, np.cos(t)])
    img = Raycaster(plate).render(Intrinsics.from_fov(640, 480, 60.0), look_at(eye, np.zeros(3)))
    a = view_areas(img.points, img.normals, *Intrinsics.from_fov(640, 480, 60.0).as_array()[:2])
    assert a.sum() == pytest.approx(0.01, rel=0.03)


def test_a_dense_cloud_of_equal_areas_gives_the_mesh_features():
    """The mesh's own surface sample given as a cloud (each point its share of the area) is binned
    exactly as the mesh path bins it."""
    mesh = trimesh.creation.capsule(height=0.08, radius=0.03)
    gripper = load_gripper("panda")
    spec = FeatureSpec()
    pts, area, nrm = surface_sample(mesh, spec.points)
    poses = demo_poses(mesh, 300, np.random.default_rng(2))
    X_mesh = GraspFeaturizer(mesh, gripper, spec)(poses)
    X_cloud = GraspFeaturizer.from_cloud(pts, nrm, np.full(len(pts), area), gripper, spec)(poses)
    assert X_mesh[:, :-1].sum() > 0
    np.testing.assert_allclose(X_cloud, X_mesh, rtol=1e-5, atol=1e-6)


def test_a_larger_cloud_is_subsampled_keeping_its_area_and_an_empty_one_sees_nothing():
    gripper = load_gripper("panda")
    spec = FeatureSpec(input="view", points=256)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.02, 0.02, (5000, 3))
    f = GraspFeaturizer.from_cloud(pts, np.tile([1.0, 0, 0], (5000, 1)), np.full(5000, 1e-6), gripper, spec)
    assert len(f.points) == 256 and f.total_area == pytest.approx(5000 * 1e-6)
    pose = grasp_pose(tcp=[0.0, 0.0, 0.0], approach=[0, 0, -1], closing=[1, 0, 0])
    assert f(pose[None]).sum() > 0
    # a depth camera's missing pixels (NaN) are left out, not spread over every feature
    holes = pts[:300].copy()
    holes[::3] = np.nan
    fh = GraspFeaturizer.from_cloud(holes, np.tile([1.0, 0, 0], (300, 1)), np.full(300, 1e-6), gripper, spec)
    assert len(fh.points) == 200 and np.isfinite(fh(pose[None])).all() and fh(pose[None]).sum() > 0
    empty = GraspFeaturizer.from_cloud(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), gripper, spec)
    assert not empty(pose[None]).any()
    with pytest.raises(ConfigError, match="as many normals and areas"):
        GraspFeaturizer.from_cloud(pts, pts[:10], np.ones(5000), gripper, spec)
    with pytest.raises(ConfigError, match="unknown model input"):
        FeatureSpec(input="photo")


def test_each_pose_sees_one_view_whatever_its_batch():
    box = trimesh.creation.box(extents=[0.04, 0.06, 0.1])
    gripper = load_gripper("panda")
    spec = FeatureSpec(input="view", views=4)
    poses = demo_poses(box, 400, np.random.default_rng(3))
    which = pose_views(poses, 4)
    assert set(which) == {0, 1, 2, 3} and np.array_equal(pose_views(poses[::-1], 4), which[::-1])
    X = grasp_features(box, gripper, spec, poses)
    assert np.array_equal(np.concatenate([grasp_features(box, gripper, spec, poses[:150]),
                                          grasp_features(box, gripper, spec, poses[150:])]), X)
    # the pose's features are those of its view's cloud, and a view sees less than the whole mesh
    views = render_views(box, view_settings(spec))
    v = int(which[0])
    alone = GraspFeaturizer.from_cloud(*view_cloud(views, v), gripper, spec)(poses[:1])
    assert np.array_equal(alone, X[:1])
    full = GraspFeaturizer(box, gripper, FeatureSpec())(poses)
    assert X[:, :-1].sum() < full[:, :-1].sum()


def test_a_view_model_trains_round_trips_and_scores_a_camera_view(dataset, tmp_path, capsys):
    from qdgset.dataset.graspfile import read_grasp_file
    from qdgset.dataset.views import write_views

    model = tmp_path / "v.qdgm"
    assert main(["train", str(dataset), "--input", "view", "--views", "4", "--quiet", "--max-trees", "50",
                 "--out", str(model)]) == 0
    m = load_model(model)
    assert m.features.input == "view" and m.features.views == 4
    mesh_file = dataset / "meshes" / "cube_5cm.obj"
    g = read_grasp_file(dataset / "grasps" / "cube_5cm.h5")
    mesh = trimesh.load(mesh_file, force="mesh")
    gripper = load_gripper("panda")
    s = m.score(mesh, g.transforms, gripper)
    assert np.array_equal(m.score(mesh, g.transforms[::-1], gripper), s[::-1])  # a pose's view is its own
    assert s[g.robust].mean() > s[~g.robust].mean()  # it learned something about its own training object
    # a views file as qdgset render writes it: its view 1's cloud, the poses in the object frame
    views = render_views(mesh, view_settings(m.features))
    write_views(tmp_path / "cube.views.h5", views)
    np.save(tmp_path / "poses.npy", g.transforms)
    assert main(["score", str(model), str(tmp_path / "cube.views.h5"), str(tmp_path / "poses.npy"), "--view", "1",
                 "--out", str(tmp_path / "s.npy")]) == 0
    expect = m.score_cloud(*view_cloud(views, 1), g.transforms, gripper)
    np.testing.assert_array_equal(np.load(tmp_path / "s.npy"), expect.astype(np.float32))
    # the same view in the camera frame, grasps moved there too: the same scores (the features are the gripper's)
    a, b = views.offsets[1], views.offsets[2]
    T = views.T_object_camera[1]
    cam = m.score_cloud(views.points[a:b], views.normals[a:b],
                        view_areas(views.points[a:b], views.normals[a:b], views.intrinsics.fx, views.intrinsics.fy),
                        np.linalg.inv(T)[None] @ g.transforms, gripper)
    np.testing.assert_allclose(cam, expect, atol=1e-3)
    capsys.readouterr()
    assert main(["score", str(model), str(tmp_path / "cube.views.h5"), str(tmp_path / "poses.npy"), "--view", "9",
                 "--out", str(tmp_path / "x.npy")]) == 2
    (tmp_path / "bad.views.h5").write_bytes(b"not hdf5")
    assert main(["score", str(model), str(tmp_path / "bad.views.h5"), str(tmp_path / "poses.npy"),
                 "--out", str(tmp_path / "x.npy")]) == 2
    err = capsys.readouterr().err
    assert "has views 0 to 3, not 9" in err and len(err.strip().splitlines()) == 2
    assert not (tmp_path / "x.npy").exists()
    assert main(["train", str(dataset), "--input", "view", "--views", "0", "--out", str(tmp_path / "n.qdgm")]) == 2
    # a model file whose feature spec names an unknown input is a corrupt file, in one line
    with zipfile.ZipFile(model) as z:
        meta, arrays = json.loads(z.read("meta.json")), {n: z.read(n) for n in z.namelist() if n != "meta.json"}
    meta["features"]["input"] = "photo"
    with zipfile.ZipFile(tmp_path / "odd.qdgm", "w") as z:
        z.writestr("meta.json", json.dumps(meta))
        for n, data in arrays.items():
            z.writestr(n, data)
    with pytest.raises(ConfigError, match="corrupt model file"):
        load_model(tmp_path / "odd.qdgm")
