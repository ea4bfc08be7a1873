"""``qdgset bench learn``: a fixed split by object id, the figures it reads off a search, and one
small end-to-end run on two ACRONYM objects (skipped where the ACRONYM folder is absent)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from qdgset.bench.learn import metrics, object_id, reach, split_ids
from qdgset.cli import main

ACRONYM_FILES = ("Bottle_3ae3a9b74f96fef28fe15648f042f0d9_0.000964456.h5", "Bottle_3dbd66422997d234b811ffed11682339_0.0277531.h5")


def test_split_is_by_object_id_fixed_and_never_holds_out_everything():
    names = ["Mug_aa_0.01", "Mug_aa_0.02", "Mug_bb_0.01", "Bowl_cc_0.3", "Knife_dd_0.1"]
    assert object_id("Mug_aa_0.01", "acronym") == object_id("Mug_aa_0.02", "acronym") == "Mug_aa"
    assert object_id("025_mug", "ycb") == "025_mug"
    ids = {"acronym": [object_id(n, "acronym") for n in names], "ycb": ["025_mug", "024_bowl", "003_cracker_box"]}
    held = split_ids(ids)
    assert held == split_ids({k: list(reversed(v)) for k, v in ids.items()})  # order does not matter
    assert len(held & set(ids["acronym"])) == 1 and len(held & set(ids["ycb"])) == 1  # ceil(share * n) per source
    assert split_ids({"ycb": ["only"]}) == set()  # a single object is never held out


def test_metrics_rank_the_top_tenth():
    y = np.array([1] * 10 + [0] * 90)
    perfect = metrics(y, np.linspace(1, 0, 100))
    assert perfect["auc"] == 1.0 and perfect["precision_top10"] == 1.0 and perfect["positives"] == 10
    flipped = metrics(y, np.linspace(0, 1, 100))
    assert flipped["auc"] == 0.0 and flipped["precision_top10"] == 0.0
    assert metrics(np.ones(5), np.zeros(5))["auc"] is None  # one class: no ROC AUC


def test_reach_counts_trials_until_the_nth_robust_voxel(box_obj_small):
    from qdgset.search.methods import build_search
    from qdgset.sim.trial import Evaluator

    ev = Evaluator(box_obj_small, "qdg-shake-fast", threads=1, robust_k=1)
    res = build_search("approach-robust", ev, budget=400, seed=0, batch_size=100, robust_k=1).run()
    r = reach(res, counts=(1, 5, 10**6))
    assert r["1"] is not None and r["1"] <= (r["5"] or 10**9) and r["1000000"] is None
    assert r["5"] is None or r["5"] <= res.counters.evaluations_total


@pytest.fixture
def box_obj_small():
    import trimesh

    from qdgset.objects.prepare import prepare_object

    return prepare_object(trimesh.creation.box(extents=[0.05, 0.05, 0.08]), mass=0.1, name="box")


@pytest.mark.slow
def test_bench_learn_end_to_end_and_resumes(tmp_path, capsys):
    from qdgset.bench.objects import acronym_dir

    src = acronym_dir()
    if not all((src / "grasps" / f).is_file() for f in ACRONYM_FILES):
        pytest.skip(f"ACRONYM files not found at {src} (only in the project's shared/ folder)")
    folder = tmp_path / "acronym"
    (folder / "grasps").mkdir(parents=True)
    for f in ACRONYM_FILES:
        os.symlink(src / "grasps" / f, folder / "grasps" / f)
    os.symlink(src / "meshes", folder / "meshes")
    work = tmp_path / "work"
    argv = ["bench", "learn", "--work", str(work), "--acronym", str(folder), "--no-ycb", "--acronym-sample", "12",
            "--train-budget", "80", "--budgets", "100,200", "--seeds", "0", "--judge", "none", "--max-trees", "25",
            "--prior-candidates", "400", "--protocol", "qdg-shake-fast"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "held-out objects (1)" in out and "ROC AUC" in out and "mean ratio" in out
    res = json.loads((work / "results.json").read_text())
    assert sorted(res["split"].values()) == ["held", "train"]
    assert set(res["models"]) == {"a", "b", "c", "d"}
    assert all(set(by) == {"a", "b", "c", "d", "a-view"} for by in res["scores"].values())  # (a) on one view too
    assert res["view_split"] and set(res["view_split"]) <= set(res["scores"])
    for set_name, parts in res["view_split"].items():  # grasps whose one view sees half the pads' surface, the rest
        assert set(parts) == {"sees half or more", "sees less than half"}
        # the grasps with no surface between the pads in the mesh are in neither part
        assert sum(v["n"] for v in parts.values()) <= res["scores"][set_name]["a"]["pooled"]["n"]
    assert res["models"]["c"]["train_grasps"] == min(res["models"]["b"]["train_grasps"], res["models"]["a"]["train_grasps"])
    held = next(k for k, v in res["split"].items() if v == "held")
    row = res["searches"]["objects"][held]
    assert row["default"]["seeds"] == row["prior"]["seeds"] == row["filter"]["seeds"] == 1
    assert set(row["ratio"]) == {"prior", "filter"} and set(row["ratio"]["prior"]) == {"100", "200"}
    assert (work / "learn.png").stat().st_size > 0
    assert res["label_repeatability"] is None  # --repeat-seeds 0: not measured
    # a second run reuses every dataset, search and model: the same figures; --repeat-seeds judges
    # the held-out labelled sample again (not a cache setting: it adds a figure, changes none)
    assert main(argv + ["--repeat-seeds", "1"]) == 0
    again = json.loads((work / "results.json").read_text())
    assert again["scores"] == res["scores"] and again["searches"] == res["searches"]
    out = capsys.readouterr().out
    assert "re-labelled" not in out and "judged again with seeds [1]" in out
    rep = again["label_repeatability"]
    assert rep["seeds"] == [1] and 0.0 <= rep["pooled"]["agreement"] <= 1.0 and rep["pooled"]["n"] > 0
    assert (work / "repeat-1.json").is_file()
    # a cache made with other settings is refused in one line, not mixed
    assert main([*argv[:-2], "--protocol", "qdg-shake", "--train-budget", "90"]) == 2
    assert "--train-budget 80" in capsys.readouterr().err
