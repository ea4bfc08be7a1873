"""The grasp model: features see the surface between the pads, training splits by object and is
reproducible, scores and model files round-trip, and bad input is one line with exit status 2."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
import trimesh

from qdgset.cli import main
from qdgset.dataset.errors import DatasetError
from qdgset.errors import ConfigError
from qdgset.grippers.load import load_gripper
from qdgset.grippers.panda import grasp_pose
from qdgset.learn.features import FeatureSpec, GraspFeaturizer, centre_of_mass
from qdgset.learn.model import load_model, split_objects
from qdgset.pipeline.config import parse_config
from qdgset.pipeline.runner import generate
from qdgset.pipeline.training import train_model


def test_features_see_the_surface_between_the_pads():
    box = trimesh.creation.box(extents=[0.04, 0.06, 0.1])
    f = GraspFeaturizer(box, load_gripper("panda"))
    centred = grasp_pose(tcp=[0.0, 0.0, 0.0], approach=[0, 0, -1], closing=[1, 0, 0])
    far = grasp_pose(tcp=[0.5, 0.5, 0.5], approach=[0, 0, -1], closing=[1, 0, 0])
    X = f(np.stack([centred, far]))
    b = _summary(f)
    assert X.shape == (2, f.spec.size) and X.dtype == np.float32
    assert X[0, b] > 0 and X[1, b] == 0 and X[1, :b + 3].sum() == 0  # between-pads area; nothing near the far pose
    assert np.array_equal(f(np.stack([centred, far])), X)  # deterministic
    assert np.array_equal(GraspFeaturizer(box, load_gripper("panda"))(centred[None]), X[:1])  # same sample per mesh


def _summary(f: GraspFeaturizer) -> int:
    """The column of the first summary feature (between-pads area): after the grid's channels."""
    return f.spec.grid_size


def _reference_features(f: GraspFeaturizer, mesh: trimesh.Trimesh, poses: np.ndarray) -> np.ndarray:
    """The features by their definition (docs/learning.md, "Input"), point by point in float64."""
    s, g = f.spec, f.gripper
    c0 = _summary(f)
    out = np.zeros((len(poses), s.size))
    for n, T in enumerate(poses):
        pg = (f.points - T[:3, 3]) @ T[:3, :3]
        q = np.floor((pg - f.lo) / f.cell).astype(int)
        inside = np.all((q >= 0) & (q < [s.nx, s.ny, s.nz]), axis=1)
        ncell = s.nx * s.ny * s.nz
        for (a, b, c), nrm in zip(q[inside], f._normals32[inside]):
            out[n, (a * s.ny + b) * s.nz + c] += 1
            if s.normals:
                out[n, ncell + (a * s.ny + b) * s.nz + c] += float(nrm @ T[:3, 0]) ** 2
        across = (np.abs(pg[:, 0]) <= 0.5 * g.max_opening) & (np.abs(pg[:, 1]) <= s.half_y)
        out[n, c0] = (across & (pg[:, 2] >= g.pad_z_min) & (pg[:, 2] <= g.pad_z_max)).sum()
        out[n, c0 + 1] = (across & (pg[:, 2] < g.palm_z)).sum()
        out[n, c0 + 2] = inside.sum() / len(f.points)
        if s.context:
            com = (centre_of_mass(mesh, f.points) - T[:3, 3]) @ T[:3, :3]
            out[n, c0 + 3:] = np.concatenate([com, pg.min(axis=0), pg.max(axis=0), T[:3, :3].T @ [0.0, 0.0, -1.0]])
    out[:, :c0 + 2] *= f.area_per_point / f.cell_face
    return out


def test_fast_features_match_their_definition():
    mesh = trimesh.creation.capsule(height=0.08, radius=0.03)
    mesh.apply_translation([0.3, -0.2, 0.5])  # away from the origin: the fast path centres the points
    from qdgset.grippers import demo_poses

    gripper = load_gripper("panda")
    poses = demo_poses(mesh, 400, np.random.default_rng(1))
    f = GraspFeaturizer(mesh, gripper, FeatureSpec(context=True))  # every feature there is
    fast, ref = f(poses, chunk=64), _reference_features(f, mesh, poses)
    b = _summary(f)
    assert ref[:, :b].sum() > 0 and ref[:, b].sum() > 0 and ref[:, b + 1].sum() > 0
    # the batched path rounds in float32: a point within micrometres of a cell face may change cell
    assert (np.abs(fast - ref).max(axis=1) > 1e-4).sum() <= 2
    assert np.abs(fast.sum(axis=1) - ref.sum(axis=1)).max() < 1e-3 * max(1.0, ref.sum(axis=1).max())


def test_points_on_the_grid_faces_stay_in_their_grasp():
    """Regression: with grid offsets near -n/2 (a grasp near the sample's centre), ``Q < o + n``
    held while ``Q - o`` rounded to ``n`` in float32, and the point was binned past its grasp's last
    cell (a crash at a batch's last grasp, a neighbour cell elsewhere)."""
    from scipy.spatial.transform import Rotation

    f = GraspFeaturizer(trimesh.creation.box(extents=[0.05, 0.05, 0.05]), load_gripper("panda"))
    rng = np.random.default_rng(0)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rotation.random(random_state=1).as_matrix(), [0.31, -0.17, 0.23]
    pg = f.lo + rng.random((4000, 3)) * (f.hi - f.lo)  # points on the grid's faces, gripper frame
    face = rng.integers(0, 4, len(pg))
    pg[face == 0, 0], pg[face == 1, 2], pg[face == 2, 1], pg[face == 3, 0] = f.hi[0], f.hi[2], f.hi[1], f.lo[0]
    f.points = pg @ T[:3, :3].T + T[:3, 3]
    f._centre = T[:3, 3] + np.array([0.001, -0.002, 0.0015])
    f._points32 = (f.points - f._centre).astype(np.float32)
    f._normals32 = np.tile(np.float32([1.0, 0.0, 0.0]), (len(pg), 1))
    poses = np.repeat(T[None], 2000, axis=0)
    poses[:, :3, 3] += rng.normal(scale=1e-7, size=(2000, 3))
    X = f(poses)
    ncell = f.spec.nx * f.spec.ny * f.spec.nz
    counts = X[:, :ncell].sum(axis=1) * f.cell_face / f.area_per_point
    assert X.shape == (2000, f.spec.size) and (counts <= len(pg) + 1e-3).all()


def test_the_normal_channel_sees_which_faces_face_the_pads():
    """A 4 cm cube grasped across two faces: the area between the pads is all on faces whose normal
    is the closing axis ((n . x)² = 1 there, 0 on the other four faces), so the aligned channel
    holds the x-faces' area; turned 45° about the approach axis, every side face gives 1/2."""
    cube = trimesh.creation.box(extents=[0.04, 0.04, 0.04])
    f = GraspFeaturizer(cube, load_gripper("panda"))
    ncell = f.spec.nx * f.spec.ny * f.spec.nz
    square = grasp_pose(tcp=[0.0, 0.0, 0.0], approach=[0, 0, -1], closing=[1, 0, 0])
    turned = grasp_pose(tcp=[0.0, 0.0, 0.0], approach=[0, 0, -1], closing=[1, 1, 0])
    X = f(np.stack([square, turned]))
    area, aligned = X[:, :ncell], X[:, ncell:2 * ncell]
    assert f.spec.normals and (aligned <= area + 1e-6).all()
    # the square grasp: its aligned area is what lies on the two x-faces
    pg = (f.points - square[:3, 3]) @ square[:3, :3]
    inside = np.all((pg >= f.lo) & (pg < f.hi), axis=1)
    on_x = inside & (np.abs(np.abs(f.points[:, 0]) - 0.02) < 1e-9)
    scale = f.area_per_point / f.cell_face
    assert aligned[0].sum() == pytest.approx(on_x.sum() * scale, rel=1e-3) and 0 < on_x.sum() < inside.sum()
    side = inside & (np.abs(np.abs(f.points[:, 2]) - 0.02) > 1e-9)  # top and bottom faces give 0 either way
    assert aligned[1].sum() == pytest.approx(0.5 * side.sum() * scale, rel=0.05)


def test_a_model_file_from_before_the_normal_channel_still_loads(dataset, tmp_path):
    m = train_model([dataset], label="robust", seed=0, max_trees=25, features=FeatureSpec(normals=False))
    path = m.save(tmp_path / "m.qdgm")
    with zipfile.ZipFile(path) as z:
        meta, arrays = json.loads(z.read("meta.json")), {n: z.read(n) for n in z.namelist() if n != "meta.json"}
    del meta["features"]["normals"], meta["features"]["context"], meta["features"]["input"], meta["features"]["views"]
    with zipfile.ZipFile(tmp_path / "old.qdgm", "w") as z:
        z.writestr("meta.json", json.dumps(meta))
        for n, data in arrays.items():
            z.writestr(n, data)
    old = load_model(tmp_path / "old.qdgm").features
    assert old.normals is False and old.context is False and old.input == "mesh"


def test_context_features_place_the_object_in_the_hand():
    """A 4 x 6 x 10 cm box whose centre is 3 cm along the approach axis beyond the pad centre: the
    centre of mass reads (0, 0, tcp_z + 0.03) in the gripper frame, and the surface spans the box's
    extents about it along the gripper's axes (x closing = the box's x, z approach = the box's -z);
    gravity (the mesh frame's -z) points along the approach axis. A scan with holes has no volume:
    its centre is the surface sample's centroid."""
    box = trimesh.creation.box(extents=[0.04, 0.06, 0.1])
    gripper = load_gripper("panda")
    assert not FeatureSpec().context  # off by default (docs/learning.md, "Input")
    f = GraspFeaturizer(box, gripper, FeatureSpec(context=True))
    T = grasp_pose(tcp=[0.0, 0.0, 0.03], approach=[0, 0, -1], closing=[1, 0, 0])
    ctx = f(T[None])[0, -12:]
    assert f.spec.context and f.spec.size == _summary(f) + 3 + 12
    com, lo, hi, down = ctx[:3], ctx[3:6], ctx[6:9], ctx[9:]
    assert np.allclose(down, [0.0, 0.0, 1.0], atol=1e-6)
    assert np.allclose(com, [0.0, 0.0, gripper.tcp_z + 0.03], atol=1e-6)
    assert np.allclose(hi - lo, [0.04, 0.06, 0.1], atol=1e-5) and np.allclose(0.5 * (lo + hi), com, atol=1e-5)
    open_box = box.copy()
    open_box.update_faces(np.arange(len(box.faces)) > 1)  # one face gone: not watertight
    pts = f.points
    assert np.allclose(centre_of_mass(open_box, pts), pts.mean(axis=0))


def test_split_keeps_lineages_together_and_takes_from_every_source():
    names = ["a", "a_aug", "b", "b_aug", "c", "d", "e"]
    groups = ["a", "a", "b", "b", "c", "d", "e"]
    sources = ["s1", "s1", "s1", "s1", "s1", "s2", "s2"]
    val = split_objects(names, groups, sources, seed=0, share=0.34)
    assert ("a" in val) == ("a_aug" in val) and ("b" in val) == ("b_aug" in val)
    assert any(n in val for n in ("a", "b", "c")) and any(n in val for n in ("d", "e"))
    assert not {"a", "b", "c"} <= val and not {"d", "e"} <= val
    assert split_objects(names, groups, sources, seed=0, share=0.34) == val


def test_train_is_reproducible_and_the_model_file_round_trips(dataset, tmp_path):
    a = train_model([dataset], seed=3, max_trees=75, log=None)
    b = train_model([dataset], seed=3, max_trees=75, log=None)
    assert a.meta["val_objects"] and set(a.meta["val_objects"]).isdisjoint(a.meta["train_objects"])
    a.save(tmp_path / "a.qdgm")
    m = load_model(tmp_path / "a.qdgm")
    assert m.meta["gripper"] == "panda" and m.meta["protocol"].startswith("qdg-shake-fast@") and m.meta["label"] == "robust"
    mesh = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    from qdgset.grippers import demo_poses

    poses = demo_poses(mesh, 300, np.random.default_rng(0))
    pa, pb = a.score(mesh, poses, load_gripper("panda")), b.score(mesh, poses, load_gripper("panda"))
    assert np.array_equal(pa, pb) and np.array_equal(m.score(mesh, poses, load_gripper("panda")), pa)
    assert ((pa >= 0) & (pa <= 1)).all() and pa.std() > 0
    with pytest.raises(ConfigError, match="trained for gripper 'panda'"):
        m.score(mesh, poses, load_gripper("wsg50"))


def test_cli_train_score_and_bad_input(dataset, tmp_path, capsys):
    model = tmp_path / "m.qdgm"
    assert main(["train", str(dataset), "--quiet", "--max-trees", "50", "--out", str(model)]) == 0
    assert "validation ROC AUC" in capsys.readouterr().out
    mesh = dataset / "meshes" / "cube_5cm.obj"
    from qdgset.dataset.graspfile import read_grasp_file

    g = read_grasp_file(dataset / "grasps" / "cube_5cm.h5")
    np.save(tmp_path / "poses.npy", g.transforms)
    assert main(["score", str(model), str(mesh), str(tmp_path / "poses.npy"), "--out", str(tmp_path / "s.npy")]) == 0
    s = np.load(tmp_path / "s.npy")
    assert s.shape == (len(g),) and s.dtype == np.float32
    assert s[g.robust].mean() > s[~g.robust].mean()  # it learned something about its own training object
    capsys.readouterr()
    # another gripper, a corrupt or foreign model, a missing mesh: one line, status 2
    assert main(["score", str(model), str(mesh), str(tmp_path / "poses.npy"), "--gripper", "wsg50",
                 "--out", str(tmp_path / "x.npy")]) == 2
    (tmp_path / "bad.qdgm").write_bytes(b"not a zip")
    assert main(["score", str(tmp_path / "bad.qdgm"), str(mesh), str(tmp_path / "poses.npy"), "--out", str(tmp_path / "x.npy")]) == 2
    with zipfile.ZipFile(tmp_path / "foreign.qdgm", "w") as z:
        z.writestr("meta.json", json.dumps({"format": "other"}))
    assert main(["score", str(tmp_path / "foreign.qdgm"), str(mesh), str(tmp_path / "poses.npy"), "--out", str(tmp_path / "x.npy")]) == 2
    assert main(["score", str(model), str(tmp_path / "nope.obj"), str(tmp_path / "poses.npy"), "--out", str(tmp_path / "x.npy")]) == 2
    err = capsys.readouterr().err
    assert "trained for gripper" in err and "corrupt model file" in err and "not a qdgset grasp model" in err
    assert not (tmp_path / "x.npy").exists()
    assert main(["train", str(tmp_path / "nothing"), "--out", str(tmp_path / "n.qdgm")]) == 2
    assert main(["train", str(dataset), "--label", "flex", "--out", str(tmp_path / "n.qdgm")]) == 2  # no FleX label
    assert not (tmp_path / "n.qdgm").exists()


def test_an_empty_dataset_or_one_label_only_is_refused(tmp_path):
    from qdgset.learn.model import fit

    with pytest.raises(ConfigError, match="one label only"):
        fit(np.zeros((4, 3)), np.zeros(4), np.zeros((0, 3)), np.zeros(0))
    from qdgset.dataset.catalog import create_catalog

    create_catalog(tmp_path / "empty").close()
    with pytest.raises(ConfigError, match="no done object"):
        train_model([tmp_path / "empty"], log=None)


def test_the_learned_bootstrap_seeds_generation_0_and_counts_every_trial(dataset, tmp_path):
    from qdgset.objects.prepare import prepare_object
    from qdgset.search.prior import prior_population
    from qdgset.sim.trial import Evaluator

    model = train_model([dataset], seed=0, max_trees=50, log=None)
    model.save(tmp_path / "m.qdgm")
    box = trimesh.creation.box(extents=[0.045, 0.06, 0.09])
    ev = Evaluator(prepare_object(box, mass=0.15, name="box"), "qdg-shake-fast@3")
    genomes, info = prior_population(model, ev, "approach-robust", candidates=3000, size=100, seed=1)
    assert len(genomes) == info["chosen"] <= 100 and info["decoded"] <= 3000 and info["cpu_s"] >= 0
    assert info["mean_score_chosen"] > info["mean_score_all"]
    again, _ = prior_population(model, ev, "approach-robust", candidates=3000, size=100, seed=1)
    assert np.array_equal(again, genomes)
    with pytest.raises(ConfigError, match="no genome space"):
        prior_population(model, ev, "antipodal")
    with pytest.raises(ConfigError, match="protocol"):
        prior_population(model, Evaluator(prepare_object(box, mass=0.15, name="box"), "qdg-shake@1"), "approach-robust")
    # the prior as an offspring filter: 4x the offspring asked, the best-scoring quarter simulated
    from qdgset.search.methods import build_search
    from qdgset.search.prior import PriorFilter

    search = build_search("approach-robust", ev, budget=300, seed=0, batch_size=50, initial_genomes=genomes[:50])
    search.scheduler = PriorFilter(search.scheduler, model, ev, factor=4)
    res = search.run()
    assert res.counters.evaluations_total >= 300 and search.scheduler.scored > 0 and search.scheduler.cpu_s >= 0
    prop = PriorFilter(search.scheduler.inner, model, ev, factor=4).ask(np.random.default_rng(0), 40)
    assert len(prop) == 40
    with pytest.raises(ConfigError, match="at least 1"):
        PriorFilter(search.scheduler.inner, model, ev, factor=0)
    # the command line: generation 0 is the prior's choice, simulated and counted like any trial
    mesh = tmp_path / "box.stl"
    box.export(mesh)
    out = tmp_path / "g.h5"
    assert main(["search", str(mesh), "--mass", "0.15", "--budget", "150", "--batch", "50", "--protocol", "qdg-shake-fast@3",
                 "--prior", str(tmp_path / "m.qdgm"), "--prior-candidates", "2000", "--quiet", "--out", str(out)]) == 0
    from qdgset.dataset.graspfile import read_grasp_file

    g = read_grasp_file(out)
    prior = json.loads(g.run["prior"])
    assert prior["chosen"] <= 50 and prior["candidates"] == 2000
    from qdgset.search.prior import PRIOR_FILTER_FACTOR

    assert prior["filter"] == PRIOR_FILTER_FACTOR == 4 and prior["filter_scored"] > 0  # on with a prior by default
    counters = json.loads(g.run["search_counters"])
    assert counters["evaluations_total"] == g.run["evaluations_total"] >= 150
    assert main(["search", str(mesh), "--budget", "50", "--prior", str(tmp_path / "m.qdgm"), "--prior-filter", "-1",
                 "--quiet", "--out", str(tmp_path / "x.h5")]) == 2 and not (tmp_path / "x.h5").exists()
    off = tmp_path / "off.h5"
    assert main(["search", str(mesh), "--mass", "0.15", "--budget", "150", "--batch", "50", "--protocol", "qdg-shake-fast@3",
                 "--prior", str(tmp_path / "m.qdgm"), "--prior-candidates", "2000", "--prior-filter", "0", "--quiet",
                 "--out", str(off)]) == 0
    assert "filter" not in json.loads(read_grasp_file(off).run["prior"])


def test_generate_with_a_prior_seeds_core_objects_and_pins_the_model(dataset, tmp_path):
    """``prior = MODEL`` in a generate config: every core object's generation 0 is the model's choice
    (recorded in run/prior), augmentations still bootstrap from their core, and the settings hash
    holds the model's content, so a retrained model does not resume the dataset silently."""
    from qdgset.dataset.graspfile import read_run_attrs

    model = train_model([dataset], seed=0, max_trees=50, log=None)
    mpath = model.save(tmp_path / "m.qdgm")
    # k of k (@3) with k = 1: a budget of 120 must leave generations after the first for the filter
    data = {"budget": 120, "batch_size": 60, "dr_trials": 1, "protocol": "qdg-shake-fast@3", "prior": "m.qdgm",
            "prior_candidates": 2000, "augmentation": {"count": 1},
            "sources": [{"kind": "builtin", "options": {"names": ["box_small"]}}]}
    cfg = parse_config(data, base_dir=tmp_path)
    assert cfg.prior == str(mpath.resolve()) and "prior" in cfg.result_settings()
    out = tmp_path / "ds"
    generate(cfg, out, workers=0, progress=False, quiet=True, report=False)
    core = read_run_attrs(out / "grasps" / "box_small.h5")
    prior = json.loads(core["prior"]) if isinstance(core["prior"], str) else core["prior"]
    assert prior["candidates"] == 2000 and 0 < prior["chosen"] <= 60 and prior["cpu_s"] >= 0
    assert prior["filter"] == 4 and prior["filter_scored"] > 0 and cfg.result_settings()["prior"]["filter"] == 4
    from qdgset.pipeline.config import DEFAULT_PRIOR_FILTER
    from qdgset.search.prior import PRIOR_FILTER_FACTOR

    assert DEFAULT_PRIOR_FILTER == PRIOR_FILTER_FACTOR
    assert parse_config({**data, "prior_filter": 0}, base_dir=tmp_path).settings_hash() != cfg.settings_hash()
    with pytest.raises(ConfigError, match="prior_filter must be >= 0"):
        parse_config({**data, "prior_filter": -2}, base_dir=tmp_path)
    aug = [p for p in (out / "grasps").glob("*.h5") if p.name != "box_small.h5"]
    assert aug and all("prior" not in read_run_attrs(p) for p in aug)
    # another model of the same gripper and protocol changes the settings: the dataset is not resumed
    train_model([dataset], seed=1, max_trees=25, log=None).save(mpath)
    assert parse_config(data, base_dir=tmp_path).settings_hash() != cfg.settings_hash()
    from qdgset.pipeline.objecttask import TaskSettings
    from qdgset.pipeline.tasks import _prior_model

    ts = TaskSettings.from_config(cfg, method="approach-robust", seed=0, core=True)
    assert ts.prior == cfg.prior and ts.prior_sha256 == cfg.prior_sha256
    assert TaskSettings.from_config(cfg, method="approach-robust", seed=0, core=False).prior is None
    _prior_model.cache_clear()  # a worker reads the file once; this one read it during the run above
    with pytest.raises(DatasetError, match="changed since the job was configured"):
        _prior_model(ts.prior, ts.prior_sha256)
    # refused in one line: a missing model, another gripper's model, a method without a genome space
    with pytest.raises(ConfigError, match="no such model file"):
        parse_config({**data, "prior": "nope.qdgm"}, base_dir=tmp_path)
    with pytest.raises(ConfigError, match="trained for gripper 'panda'"):
        parse_config({**data, "gripper": "wsg50"}, base_dir=tmp_path)
    with pytest.raises(ConfigError, match="no genome space"):
        parse_config({**data, "method": "antipodal"}, base_dir=tmp_path)


def test_early_stopping_keeps_only_trees_that_pay_for_themselves():
    """Steps of 25 trees that raise the validation AUC by less than ``min_gain`` are not kept:
    with an unreachable gain the first step is the model, after ``patience`` more steps."""
    from qdgset.learn.model import fit

    rng = np.random.default_rng(0)
    X = rng.normal(size=(600, 5)).astype(np.float32)
    y = (X[:, 0] + 0.5 * rng.normal(size=600) > 0).astype(np.int8)
    est, fig = fit(X[:400], y[:400], X[400:], y[400:], seed=0, min_gain=1.0)
    assert fig["rounds"] == 25 and len(fig["history"]) == 4 and est.n_iter_ == 25
    _, free = fit(X[:400], y[:400], X[400:], y[400:], seed=0, min_gain=0.0, max_rounds=100)
    assert free["rounds"] >= 25 and len(free["history"]) >= len(fig["history"])
