from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from qdgset.cli import main


@pytest.fixture(scope="module")
def box_mesh(tmp_path_factory):
    d = tmp_path_factory.mktemp("mesh")
    path = d / "box.stl"
    trimesh.creation.box(extents=[0.04, 0.06, 0.10]).export(path)
    return path


def test_search_cli_writes_grasp_file(box_mesh, tmp_path, capsys):
    from qdgset.dataset.graspfile import read_grasp_file

    out = tmp_path / "g.h5"
    rc = main(["search", str(box_mesh), "--mass", "0.15", "--method", "contact-me-scs", "--budget", "200", "--batch", "100", "--seed", "2", "--protocol", "qdg-shake-fast", "--quiet", "--out", str(out)])
    assert rc == 0
    g = read_grasp_file(out)
    run = g.run
    assert run["method"] == "contact-me-scs"
    assert run["protocol"].startswith("qdg-shake-fast@")
    assert json.loads(run["protocol_settings"])["name"] == "qdg-shake-fast"
    assert run["seed"] == 2
    assert run["evaluations_total"] >= 200
    assert 0 < run["evaluations_valid_first"] <= run["evaluations_total"]
    assert run["space"] == "contact"
    assert g.genomes is not None and g.genomes.shape[1] == 7
    assert np.allclose(g.descriptors, g.transforms[:, :3, 3])
    elite = g.extra_qualities["search/elite"].astype(bool)
    # the success archive is exactly the elites; every other row is a negative
    assert np.array_equal(elite, g.success)
    assert g.mesh_path().name == "box.stl"
    counters = json.loads(run["search_counters"])
    assert counters["evaluations_total"] == run["evaluations_total"]
    assert "wrote" in capsys.readouterr().out

    # same seed, same file content
    out2 = tmp_path / "g2.h5"
    main(["search", str(box_mesh), "--mass", "0.15", "--method", "contact-me-scs", "--budget", "200", "--batch", "100", "--seed", "2", "--protocol", "qdg-shake-fast", "--quiet", "--out", str(out2)])
    g2 = read_grasp_file(out2)
    assert np.array_equal(g.transforms, g2.transforms)
    assert np.array_equal(g.labels["robust"], g2.labels["robust"])

    # bootstrap from the first file: its successes, evaluated once, then stop
    out3 = tmp_path / "g3.h5"
    rc = main(["search", str(box_mesh), "--mass", "0.15", "--method", "contact-me-scs", "--bootstrap", str(out), "--stop-after-bootstrap", "--protocol", "qdg-shake-fast", "--quiet", "--out", str(out3)])
    assert rc == 0
    g3 = read_grasp_file(out3)
    assert g3.run["bootstrap_from"] == str(out)
    assert json.loads(g3.run["search_counters"])["nominal_trials"] == int(g.success.sum())
    assert int(g3.success.sum()) == int(g.success.sum())


def test_search_cli_user_errors(box_mesh, tmp_path, capsys):
    assert main(["search", str(box_mesh), "--method", "nope", "--out", str(tmp_path / "x.h5")]) == 2
    assert "unknown search method" in capsys.readouterr().err
    assert main(["search", str(tmp_path / "missing.stl"), "--out", str(tmp_path / "x.h5")]) == 2
    assert main(["search", str(box_mesh), "--budget", "0", "--out", str(tmp_path / "x.h5")]) == 2
    assert main(["search", str(box_mesh), "--out", str(tmp_path / "x.txt")]) == 2
    assert main(["search", str(box_mesh), "--stop-after-bootstrap", "--out", str(tmp_path / "x.h5")]) == 2


def test_bench_search_one_quick_run(tmp_path, capsys):
    out = tmp_path / "bench"
    args = ["bench", "search", "--objects", "box", "--methods", "antipodal", "--budget", "60", "--seeds", "1", "--protocol", "qdg-shake-fast", "--judge", "none", "--out", str(out)]
    assert main(args) == 0
    rec = json.loads((out / "results.jsonl").read_text())
    assert rec["method"] == "antipodal" and rec["run"]["evaluations_total"] >= 60 and rec["protocol"].startswith("qdg-shake-fast@")
    cp = rec["checkpoints"][0]
    assert cp["budget"] == 60 and cp["trials"] <= 60 and cp["judged"] is None
    assert main(args + ["--resume"]) == 0
    assert "0 runs to do" in capsys.readouterr().out
    assert main(["bench", "search", "--objects", "box", "--methods", "nope", "--budget", "60"]) == 2
    assert main(["bench", "search", "--objects", "box", "--budgets", "60,x"]) == 2


def test_checkpoint_figures_and_first_judged(box_evaluator):
    """Figures read at checkpoints from the log; the judge runs on the oldest successes of each voxel."""
    from qdgset.bench.search import checkpoint_figures, first_judged
    from qdgset.search.methods import DEFAULT_METHOD, build_search

    res = build_search(DEFAULT_METHOD, box_evaluator, budget=400, seed=0, batch_size=100).run()
    s = res.samples
    cells = res.archive.index_of(s["poses"][:, :3, 3])
    success = s["labels"]["success"] == 1

    class Recorder:  # the real MuJoCo evaluator as the judge, recording what it is asked
        def __init__(self):
            self.asked = []

        def evaluate(self, poses, *, seed, dr_trials):
            self.asked.append(len(poses))
            return box_evaluator.evaluate(poses, seed=seed, dr_trials=dr_trials)

    judge = Recorder()
    judged, ran = first_judged(judge, s["poses"], cells, success, 0)
    assert ran == sum(judge.asked) and ran <= success.sum()
    # judged rows are successes, one per voxel at most, and every voxel with a fitness-2 success has one
    assert np.all(success[judged]) and len(np.unique(cells[judged])) == judged.sum()
    fit2 = success & (s["labels"]["fitness"] == 2)
    assert set(cells[judged]) == set(cells[fit2])
    # the judged row of a voxel is its oldest fitness-2 success (same engine: same labels)
    for c in np.unique(cells[judged])[:20]:
        assert np.flatnonzero(judged & (cells == c))[0] == np.flatnonzero(fit2 & (cells == c))[0]
    cps = checkpoint_figures(res, [100, 250, 10_000], judged)
    assert [c["budget"] for c in cps] == [100, 250, 10_000]
    assert all(c["trials"] <= c["budget"] for c in cps)
    assert cps[-1]["robust"] == res.archive.stats().robust and cps[-1]["stopped_early"]
    assert cps[-1]["successful"] == res.archive.stats().successful
    assert [c["robust"] for c in cps] == sorted(c["robust"] for c in cps)
    assert cps[-1]["judged"] == len(np.unique(cells[fit2]))


@pytest.mark.slow
def test_bench_search_quick(box_mesh, tmp_path, capsys):
    brick = tmp_path / "brick.stl"
    brick.write_bytes(box_mesh.read_bytes())
    out = tmp_path / "bench"
    args = ["bench", "search", "--objects", f"box,{brick}@0.15", "--methods", "default,contact-me-scs,antipodal", "--budgets", "80,150",
            "--seeds", "1", "--protocol", "qdg-shake-fast", "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "robust voxels / best baseline's (own labels)" in text and "judged voxels / best baseline's (second engine)" in text
    assert "at 80 simulated trials" in text and "at 150 simulated trials" in text
    lines = (out / "results.jsonl").read_text().splitlines()
    assert len(lines) == 2 * 3 * 1  # objects x methods x seeds
    rec = json.loads(lines[0])
    assert rec["judge"] == "pybullet" and rec["checkpoints"][1]["judged"] is not None
    assert all(c["robust_judged"] <= min(c["robust"], c["judged"] + c["robust"]) for r in map(json.loads, lines) for c in r["checkpoints"])
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["150"]["per_object"]) == {"box", "brick"}
    assert "default_over_best_baseline_judged" in summary["150"]["ratios"]
    assert "robust voxels the second engine also holds" in text
    assert (out / "robust_vs_evaluations.png").stat().st_size > 1000
    # resume reuses every run
    assert main(args + ["--resume"]) == 0
    assert "0 runs to do" in capsys.readouterr().out
