"""The model file is data (issue 36): the trees are arrays, loading one runs no code, scores are
bit-identical to the fitted estimator's, every malformed file is one line with exit status 2 and
nothing written, and an old pickled file is unpickled only by ``train --convert ... --trust-pickle``."""

from __future__ import annotations

import io
import json
import os
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest
import trimesh

from qdgset.cli import main
from qdgset.errors import ConfigError
from qdgset.grippers import demo_poses
from qdgset.grippers.load import load_gripper
from qdgset.learn.features import FeatureSpec, GraspFeaturizer
from qdgset.learn.model import GraspModel, convert_pickled_model, fit, load_model, meta_for
from qdgset.learn.trees import TreeEnsemble


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A model fitted on a box's features with a made-up label (no simulation), its estimator, the
    box as a mesh file and 2,000 poses on it."""
    work = tmp_path_factory.mktemp("model_file")
    gripper = load_gripper("panda")
    box = trimesh.creation.box(extents=[0.05, 0.07, 0.12])
    spec = FeatureSpec()
    poses = demo_poses(box, 3000, np.random.default_rng(0))
    X = GraspFeaturizer(box, gripper, spec)(poses)
    col = spec.grid_size  # the between-pads area
    y = (X[:, col] + np.random.default_rng(1).normal(0, X[:, col].std(), len(X)) > np.median(X[:, col])).astype(np.int8)
    est, _ = fit(X[:2000], y[:2000], X[2000:], y[2000:], seed=0, max_rounds=50)
    model = GraspModel(estimator=est, features=spec, meta=meta_for(gripper, None, "robust"))
    mesh_file = work / "box.stl"
    box.export(mesh_file)
    test_poses = demo_poses(box, 2000, np.random.default_rng(2))
    np.save(work / "poses.npy", test_poses)
    path = model.save(work / "m.qdgm")
    return {"work": work, "est": est, "model": model, "path": path, "mesh": box, "mesh_file": mesh_file,
            "poses": test_poses, "poses_file": work / "poses.npy", "gripper": gripper}


def _members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in z.namelist()}


def _write(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        for n, data in members.items():
            z.writestr(n, data)
    return path


def _npy(a: np.ndarray, allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=allow_pickle)
    return buf.getvalue()


def _old_file(path: Path, est, meta: dict) -> Path:
    """A model file of format 1, as qdgset wrote it before issue 36: the estimator pickled."""
    return _write(path, {"meta.json": json.dumps({"format": "qdgset-grasp-model/1", **meta}).encode(),
                         "model.pkl": pickle.dumps(est, protocol=4)})


class _Evil:
    """What the issue's crafted file held: unpickling it runs a shell command."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def _one_line_refusal(capsys, argv: list[str], *, must_not_exist: list[Path], says: str) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert len(err.splitlines()) == 1 and says in err and "Traceback" not in err, err
    for p in must_not_exist:
        assert not p.exists(), p
    return err


# ------------------------------------------------------------------------------------ the scores


def test_scores_are_the_estimators_bit_for_bit_and_the_file_holds_no_pickle(small):
    est, model, path = small["est"], small["model"], small["path"]
    X = GraspFeaturizer(small["mesh"], small["gripper"], model.features)(small["poses"])
    before = est.predict_proba(X.astype(np.float32))[:, 1]  # what model.score was before issue 36
    loaded = load_model(path)
    after = loaded.score(small["mesh"], small["poses"], small["gripper"])
    assert np.array_equal(before, after) and np.array_equal(model.score(small["mesh"], small["poses"], small["gripper"]), after)
    assert before.std() > 0
    # the pickled estimator of the old format gives the same numbers too
    assert np.array_equal(pickle.loads(pickle.dumps(est)).predict_proba(X.astype(np.float32))[:, 1], after)
    members = _members(path)
    assert sorted(members) == ["meta.json", "trees/baseline.npy", "trees/classes.npy", "trees/nodes.npy",
                               "trees/offsets.npy"]
    meta = json.loads(members["meta.json"])
    assert meta["format"] == "qdgset-grasp-model/2"
    assert meta["trees"] == {"kind": "hist-gradient-boosting", "n_features": model.features.size,
                             "n_trees": est.n_iter_}
    assert all(b"\x80" not in data[:2] for data in members.values())  # no member starts as a pickle


def test_the_numpy_walk_gives_the_compiled_walks_numbers(small):
    trees = load_model(small["path"]).estimator
    X = GraspFeaturizer(small["mesh"], small["gripper"], small["model"].features)(small["poses"]).astype(np.float64)
    X[::7, :50] = np.nan  # missing values take the side each split learned
    raw = np.zeros(len(X)) + trees.baseline[0]
    for t in range(trees.n_trees):
        raw += trees.numpy_walk(t, X)
    assert np.array_equal(raw, trees.raw_predict(X))
    with pytest.raises(ValueError, match="the model reads"):
        trees.raw_predict(X[:, :-1])


def test_a_model_trained_as_in_the_readme_scores_as_its_estimator(dataset, tmp_path, monkeypatch):
    """``train_model([...], log=None)`` with its defaults (README's example): the loaded file's
    scores equal the fitted estimator's ``predict_proba``, bit for bit."""
    from qdgset.learn.views import grasp_features
    from qdgset.pipeline import training

    fitted = {}

    def keep(*args, **kw):
        est, figures = fit(*args, **kw)
        fitted["est"] = est
        return est, figures

    monkeypatch.setattr(training, "fit", keep)
    m = training.train_model([dataset], log=None)
    mesh = trimesh.load(dataset / "meshes" / "cube_5cm.obj", force="mesh")
    gripper = load_gripper("panda")
    poses = demo_poses(mesh, 1500, np.random.default_rng(5))
    before = fitted["est"].predict_proba(grasp_features(mesh, gripper, m.features, poses).astype(np.float32))[:, 1]
    after = load_model(m.save(tmp_path / "readme.qdgm")).score(mesh, poses, gripper)
    assert np.array_equal(before, after) and before.std() > 0


# ------------------------------------------------------------------------------------ malformed files


def _mutations(small) -> dict[str, dict[str, bytes] | bytes]:
    """Name -> a damaged copy of the small model file (its members, or raw bytes)."""
    good = _members(small["path"])
    meta = json.loads(good["meta.json"])
    nodes = np.load(io.BytesIO(good["trees/nodes.npy"]))
    split = np.flatnonzero(nodes["is_leaf"] == 0)

    def with_meta(**kw) -> dict[str, bytes]:
        return {**good, "meta.json": json.dumps({**meta, **kw}).encode()}

    def with_nodes(field: str, value, where=split[:1]) -> dict[str, bytes]:
        n = nodes.copy()
        n[field][where] = value
        return {**good, "trees/nodes.npy": _npy(n)}

    def with_array(name: str, data: bytes) -> dict[str, bytes]:
        return {**good, f"trees/{name}.npy": data}

    def without(name: str) -> dict[str, bytes]:
        return {k: v for k, v in good.items() if k != name}

    raw = small["path"].read_bytes()
    npy = good["trees/nodes.npy"]
    return {
        "not a zip": b"not a zip at all",
        "truncated zip": raw[: len(raw) // 2],
        "no meta.json": without("meta.json"),
        "meta.json not JSON": {**good, "meta.json": b"{not json"},
        "meta.json a list": {**good, "meta.json": b"[1, 2]"},
        "foreign format": with_meta(format="someone-elses-model/7"),
        "no trees entry": {**good, "meta.json": json.dumps({k: v for k, v in meta.items() if k != "trees"}).encode()},
        "another kind of trees": with_meta(trees={**meta["trees"], "kind": "xgboost"}),
        "n_trees disagrees": with_meta(trees={**meta["trees"], "n_trees": meta["trees"]["n_trees"] + 1}),
        "n_features disagrees": with_meta(trees={**meta["trees"], "n_features": meta["trees"]["n_features"] + 1}),
        "n_features not a number": with_meta(trees={**meta["trees"], "n_features": "803"}),
        "feature spec huge": with_meta(features={**meta["features"], "nx": 10**9}),
        "feature spec unknown key": with_meta(features={**meta["features"], "colour": True}),
        "feature spec not a table": with_meta(features=[1, 2]),
        "gripper not a name": with_meta(gripper=["panda"]),
        "nodes missing": without("trees/nodes.npy"),
        "nodes a pickle": with_array("nodes", pickle.dumps(nodes)),
        "nodes an object array": with_array("nodes", _npy(np.array([{"a": 1}], dtype=object), allow_pickle=True)),
        "nodes an npz": with_array("nodes", (lambda b: (np.savez(b, nodes=nodes), b.getvalue())[1])(io.BytesIO())),
        "nodes truncated": with_array("nodes", npy[: len(npy) - 30]),
        "nodes of another dtype": with_array("nodes", _npy(np.zeros(len(nodes)))),
        "nodes in two dimensions": with_array("nodes", _npy(nodes.reshape(1, -1))),
        "a child out of range": with_nodes("left", 10**6),
        "a child pointing back (a loop)": with_nodes("right", 0),
        "a child of another tree": with_nodes("left", np.diff(np.load(io.BytesIO(good["trees/offsets.npy"])))[0]),
        "a feature out of range": with_nodes("feature_idx", 10**6),
        "a negative feature": with_nodes("feature_idx", -1),
        "a NaN threshold": with_nodes("num_threshold", np.nan),
        "an infinite leaf value": with_nodes("value", np.inf, np.flatnonzero(nodes["is_leaf"] == 1)[:1]),
        "a categorical split": with_nodes("is_categorical", 1),
        "is_leaf not 0 or 1": with_nodes("is_leaf", 7),
        "offsets past the nodes": with_array("offsets", _npy(np.array([0, len(nodes) + 5], dtype="<i8"))),
        "offsets of floats": with_array("offsets", _npy(np.array([0.0, float(len(nodes))]))),
        "baseline NaN": with_array("baseline", _npy(np.array([np.nan]))),
        "baseline of two numbers": with_array("baseline", _npy(np.zeros(2))),
        "classes swapped": with_array("classes", _npy(np.array([1, 0], dtype="<i8"))),
        "classes missing": without("trees/classes.npy"),
    }


def test_every_malformed_model_file_is_one_line_and_exit_2(small, capsys):
    work = small["work"]
    out = work / "s.npy"
    for i, (name, content) in enumerate(_mutations(small).items()):
        bad = work / f"bad{i}.qdgm"
        if isinstance(content, bytes):
            bad.write_bytes(content)
        else:
            _write(bad, content)
        with pytest.raises(ConfigError) as info:
            load_model(bad)
        msg = str(info.value)
        assert len(msg.splitlines()) == 1 and str(bad) in msg, (name, msg)
        assert "corrupt model file" in msg or "not a qdgset grasp model" in msg, (name, msg)
        # the same through the command line: one line on stderr, status 2, nothing written
        _one_line_refusal(capsys, ["score", str(bad), str(small["mesh_file"]), str(small["poses_file"]), "--out", str(out)],
                          must_not_exist=[out], says=str(bad))


# ------------------------------------------------------------------------------------ the crafted file


def test_the_crafted_file_of_the_issue_runs_nothing(small, tmp_path, capsys):
    """A valid model zip whose model.pkl runs ``touch MARKER`` when unpickled: ``score``, ``search
    --prior``, a ``generate`` config's ``prior`` and ``train --convert`` (with and without
    --trust-pickle) refuse it in one line, exit 2, and the marker never appears."""
    marker = tmp_path / "PWNED"
    meta = json.loads(_members(small["path"])["meta.json"])
    evil = _write(tmp_path / "evil.qdgm", {"meta.json": json.dumps({**meta, "format": "qdgset-grasp-model/1"}).encode(),
                                          "model.pkl": pickle.dumps(_Evil(marker), protocol=4)})
    out = tmp_path / "s.npy"
    mesh, poses = str(small["mesh_file"]), str(small["poses_file"])
    err = _one_line_refusal(capsys, ["score", str(evil), mesh, poses, "--out", str(out)], must_not_exist=[marker, out],
                            says="qdgset train --convert")
    assert "--trust-pickle" in err
    g = tmp_path / "g.h5"
    _one_line_refusal(capsys, ["search", mesh, "--budget", "50", "--prior", str(evil), "--quiet", "--out", str(g)],
                      must_not_exist=[marker, g], says="qdgset train --convert")
    from qdgset.pipeline.config import parse_config

    with pytest.raises(ConfigError, match="train --convert"):
        parse_config({"budget": 100, "prior": str(evil),
                      "sources": [{"kind": "builtin", "options": {"names": ["cube_5cm"]}}]}, base_dir=tmp_path)
    assert not marker.exists()
    new = tmp_path / "new.qdgm"
    _one_line_refusal(capsys, ["train", "--convert", str(evil), "--out", str(new)], must_not_exist=[marker, new],
                      says="--trust-pickle")
    # even trusted, the unpickler takes only what a fitted estimator is made of: os.system is not
    _one_line_refusal(capsys, ["train", "--convert", str(evil), "--out", str(new), "--trust-pickle"],
                      must_not_exist=[marker, new], says="system")
    # the same pickle where the current format has its arrays
    evil2 = _write(tmp_path / "evil2.qdgm", {**_members(small["path"]), "trees/nodes.npy": pickle.dumps(_Evil(marker))})
    _one_line_refusal(capsys, ["score", str(evil2), mesh, poses, "--out", str(out)], must_not_exist=[marker, out],
                      says="corrupt model file")
    # and the file is what the issue says: unpickled as qdgset did before, it runs its command
    pickle.loads(_members(evil)["model.pkl"])
    assert marker.exists()


# ------------------------------------------------------------------------------------ converting old files


def test_an_old_pickled_file_converts_only_with_trust_pickle(small, tmp_path, capsys):
    est, model = small["est"], small["model"]
    old = _old_file(tmp_path / "old.qdgm", est, {"features": model.features.to_dict(), **model.meta})
    with pytest.raises(ConfigError, match=r"format 1.*qdgset train --convert .*old\.qdgm --out NEW\.qdgm --trust-pickle"):
        load_model(old)
    new = tmp_path / "new.qdgm"
    _one_line_refusal(capsys, ["train", "--convert", str(old), "--out", str(new)], must_not_exist=[new],
                      says="--trust-pickle")
    _one_line_refusal(capsys, ["train", str(small["work"]), "--trust-pickle", "--out", str(new)], must_not_exist=[new],
                      says="--convert only")
    _one_line_refusal(capsys, ["train", "--convert", str(old), str(small["work"]), "--trust-pickle", "--out", str(new)],
                      must_not_exist=[new], says="trains nothing")
    assert main(["train", "--convert", str(old), "--out", str(new), "--trust-pickle"]) == 0
    assert "wrote" in capsys.readouterr().out
    m = load_model(new)
    assert m.meta["converted_from"]["format"] == "qdgset-grasp-model/1" and m.meta["gripper"] == "panda"
    X = GraspFeaturizer(small["mesh"], small["gripper"], m.features)(small["poses"]).astype(np.float32)
    assert np.array_equal(m.score(small["mesh"], small["poses"], small["gripper"]), est.predict_proba(X)[:, 1])
    # a current file needs no converting; the API refuses as the command does
    _one_line_refusal(capsys, ["train", "--convert", str(new), "--out", str(tmp_path / "again.qdgm"), "--trust-pickle"],
                      must_not_exist=[tmp_path / "again.qdgm"], says="already")
    with pytest.raises(ConfigError, match="trust-pickle"):
        convert_pickled_model(old)
    # an old file whose feature spec does not fit its trees is refused after unpickling, before writing
    odd = _old_file(tmp_path / "odd.qdgm", est, {"features": {**model.features.to_dict(), "nx": 3}, **model.meta})
    _one_line_refusal(capsys, ["train", "--convert", str(odd), "--out", str(tmp_path / "odd2.qdgm"), "--trust-pickle"],
                      must_not_exist=[tmp_path / "odd2.qdgm"], says="features")


def test_an_estimator_that_is_not_a_binary_numeric_one_is_refused():
    from sklearn.ensemble import HistGradientBoostingClassifier

    from qdgset.learn.trees import TreeError

    X = np.random.default_rng(0).normal(size=(200, 3))
    with pytest.raises(TreeError, match="binary"):
        TreeEnsemble.from_estimator(HistGradientBoostingClassifier(max_iter=3).fit(X, np.arange(200) % 3))
    with pytest.raises(TreeError, match="not fitted"):
        TreeEnsemble.from_estimator(HistGradientBoostingClassifier())
    with pytest.raises(TreeError, match="not a HistGradientBoostingClassifier"):
        TreeEnsemble.from_estimator(object())
    # made directly, an ensemble is checked as one read from a file: a root whose child is itself
    from qdgset.learn.trees import NODE_DTYPE

    nodes = np.zeros(1, NODE_DTYPE)
    with pytest.raises(TreeError, match="later node"):
        TreeEnsemble(nodes=nodes, offsets=np.array([0, 1]), baseline=np.zeros(1), classes=np.array([0, 1]), n_features=3)
    nodes["is_leaf"] = 1
    one = TreeEnsemble(nodes=nodes, offsets=np.array([0, 1]), baseline=np.zeros(1), classes=np.array([0, 1]), n_features=3)
    assert np.array_equal(one.predict_proba(np.zeros((4, 3)))[:, 1], np.full(4, 0.5))
