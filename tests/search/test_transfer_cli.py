"""``qdgset search AUG --bootstrap CORE.h5 --augmentation augmentations.json``: the core's grasps
transferred onto an augmentation written by ``qdgset augment``, as ``qdgset generate`` does it."""

from __future__ import annotations

import json

import pytest
import trimesh

from qdgset.cli import main
from qdgset.dataset.graspfile import read_grasp_file


@pytest.fixture(scope="module")
def core_and_aug(tmp_path_factory):
    d = tmp_path_factory.mktemp("transfer_cli")
    trimesh.creation.box(extents=[0.04, 0.05, 0.06]).export(d / "box.obj")
    assert main(["search", str(d / "box.obj"), "--budget", "300", "--seed", "2", "--quiet", "--out", str(d / "core.h5")]) == 0
    assert main(["augment", str(d / "box.obj"), "--n", "1", "--seed", "0", "--out", str(d / "augs")]) == 0
    return d


def test_transfer_with_a_variant_stopped_and_searched_on(core_and_aug):
    d = core_and_aug
    aug, js = d / "augs" / "box_aug000.obj", d / "augs" / "augmentations.json"
    core = read_grasp_file(d / "core.h5")
    args = ["search", str(aug), "--bootstrap", str(d / "core.h5"), "--augmentation", str(js), "--seed", "1", "--quiet"]
    assert main(args + ["--transfer", "robust+screen", "--budget", "400", "--out", str(d / "stop.h5")]) == 0
    g = read_grasp_file(d / "stop.h5")
    tr = json.loads(g.run["transfer"])
    assert tr["variant"] == "robust+screen" and tr["candidates"] == int(core.success_archive().labels["robust"].sum())
    assert int(g.run["evaluations_total"]) == tr["transfer_trials"]  # a variant without +search stops after the transfer
    assert sum(sum(c.values()) for c in tr["outcomes"]["poses"].values()) == tr["candidates"]
    assert main(args + ["--transfer", "robust+screen+search", "--budget", "400", "--out", str(d / "on.h5")]) == 0
    on = read_grasp_file(d / "on.h5")
    assert int(on.run["evaluations_total"]) >= 400 > json.loads(on.run["transfer"])["transfer_trials"]
    # --stop-after-bootstrap stops a searching variant too, right after the same transfer
    assert main(args + ["--transfer", "robust+screen+search", "--stop-after-bootstrap", "--out", str(d / "stopped.h5")]) == 0
    assert int(read_grasp_file(d / "stopped.h5").run["evaluations_total"]) == int(g.run["evaluations_total"])


def test_transfer_options_refused(core_and_aug, capsys):
    d = core_and_aug
    aug, js = d / "augs" / "box_aug000.obj", d / "augs" / "augmentations.json"
    assert main(["search", str(aug), "--augmentation", str(js), "--out", str(d / "x.h5")]) == 2
    assert "--augmentation needs --bootstrap" in capsys.readouterr().err
    base = ["search", str(aug), "--bootstrap", str(d / "core.h5"), "--out", str(d / "x.h5")]
    assert main(base + ["--augmentation", str(js), "--transfer", "wiggle"]) == 2
    assert "wiggle" in capsys.readouterr().err
    assert main(["search", str(d / "box.obj"), "--bootstrap", str(d / "core.h5"), "--augmentation", str(js), "--out", str(d / "x.h5")]) == 2
    assert "no augmentation of file 'box.obj'" in capsys.readouterr().err
    assert not (d / "x.h5").exists()
