"""Transfer variants (docs/method.md, "Grasp transfer"): names, the pad re-centring and depth re-fit
on boxes, the ranking and its marginal-cost stop, the pre-screen, where the trials went, and the same
files for one seed whatever the worker count."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from qdgset.errors import ConfigError
from qdgset.grippers.load import load_gripper
from qdgset.grippers.panda import grasp_pose
from qdgset.pipeline.bootstrap import (
    CORE_CLASSES, DEFAULT_VARIANT, OUTCOMES, PAPER_VARIANT, MarginalStop, centre_on_closing_line, closing_line_hits,
    core_classes, palm_clearance, parse_variant, plan_transfer, refit_depth, run_transfer, search_cost_per_robust,
    transfer_order, transfer_poses, variant_name,
)

PANDA = load_gripper("panda")


def test_variant_names_round_trip_and_errors():
    assert variant_name("paper") == PAPER_VARIANT == "paper"
    assert variant_name("default") == variant_name(DEFAULT_VARIANT)
    v = parse_variant("ranked+search+centre+screen")  # options in any order, one canonical spelling
    assert (v.base, v.centre, v.screen, v.search, v.depth) == ("ranked", True, True, True, False)
    assert v.name == "ranked+centre+screen+search"
    assert parse_variant("paper+unchanged").mapping == "unchanged"
    for bad in ("sideways", "paper+wiggle", "robust+centre+centre", "paper+genome+unchanged", "paper+unchanged+centre"):
        with pytest.raises(ConfigError):
            parse_variant(bad)


def _side_grasp(y: float, *, depth: float = 0.0) -> np.ndarray:
    """A grasp closing along the box's y axis from the +x side, pad centre at (x = 0.01 - depth, y, 0)."""
    return grasp_pose(tcp=[0.01 - depth, y, 0.0], approach=[-1.0, 0.0, 0.0], closing=[0.0, 1.0, 0.0])


def test_centring_puts_the_pad_centre_midway_on_a_stretched_box():
    core = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    aug = trimesh.creation.box(extents=[0.05, 0.075, 0.05])  # 1.5x along the closing axis
    T = _side_grasp(0.012)[None]  # 1.2 cm off-centre on the core ...
    both, sp, sm = closing_line_hits(T, core, PANDA)
    assert both[0] and sp[0] == pytest.approx(0.025 - 0.012) and sm[0] == pytest.approx(-0.025 - 0.012)
    Q = transfer_poses(T, [1.0, 1.5, 1.0], [0, 0, 0], tcp_z=PANDA.tcp_z)
    tcp = lambda P: P[:, :3, 3] + PANDA.tcp_z * P[:, :3, 2]  # noqa: E731
    assert tcp(Q)[0, 1] == pytest.approx(0.018)  # ... 1.8 cm with D: the far finger would cut into the box
    C = centre_on_closing_line(Q, T, core, [1.0, 1.5, 1.0], PANDA)
    np.testing.assert_allclose(tcp(C)[0], [tcp(Q)[0, 0], 0.0, 0.0], atol=1e-9)
    np.testing.assert_array_equal(C[:, :3, :3], Q[:, :3, :3])  # the orientation is kept
    both, sp, sm = closing_line_hits(C, aug, PANDA)  # midway on the augmented box
    assert sp[0] == pytest.approx(-sm[0]) == pytest.approx(0.0375)
    # a core grasp whose line starts inside the object on one side (no contact found) is left alone
    wide = trimesh.creation.box(extents=[0.05, 0.12, 0.05])
    assert not closing_line_hits(T, wide, PANDA)[0][0]
    np.testing.assert_array_equal(centre_on_closing_line(Q, T, wide, [1.0, 1.5, 1.0], PANDA), Q)


def test_depth_refit_keeps_the_palm_clearance():
    core = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    aug = trimesh.creation.box(extents=[0.075, 0.05, 0.05])  # 1.5x along the approach axis
    T = _side_grasp(0.0)[None]
    c0 = palm_clearance(T, core, PANDA)[0][0]
    assert c0 == pytest.approx(PANDA.tcp_z - PANDA.palm_z - 0.015)  # palm to the x = 0.025 face
    Q = transfer_poses(T, [1.5, 1.0, 1.0], [0, 0, 0], tcp_z=PANDA.tcp_z)
    assert palm_clearance(Q, aug, PANDA)[0][0] == pytest.approx(c0 - 0.0075)  # the face came 7.5 mm nearer the palm
    R = refit_depth(Q, T, core, [1.5, 1.0, 1.0], PANDA)
    assert palm_clearance(R, aug, PANDA)[0][0] == pytest.approx(c0)
    np.testing.assert_allclose(R[0, :3, 3] - Q[0, :3, 3], [0.0075, 0.0, 0.0], atol=1e-9)  # backed off along -approach
    # shrunk along the approach axis: the hand follows the face in, by the same clearance
    small = trimesh.creation.box(extents=[0.03, 0.05, 0.05])
    R2 = refit_depth(transfer_poses(T, [0.6, 1.0, 1.0], [0, 0, 0], tcp_z=PANDA.tcp_z), T, core, [0.6, 1.0, 1.0], PANDA)
    assert palm_clearance(R2, small, PANDA)[0][0] == pytest.approx(c0)


def _labels(robust, fitness, quality):
    return {"robust": np.asarray(robust), "fitness": np.asarray(fitness), "quality": np.asarray(quality, float),
            "success": np.ones(len(robust), int)}


def test_ranking_and_classes():
    lab = _labels([0, 1, 0, 0, 1], [2, 2, 1, 2, 2], [0.5, 1.0, np.nan, 0.0, 1.0])
    assert core_classes(lab).tolist() == [1, 0, 2, 1, 0]
    assert transfer_order(lab).tolist() == [1, 4, 0, 3, 2]  # robust (row order), then by quality, then the rest
    assert CORE_CLASSES[0] == "robust"


def test_search_cost_from_the_core_history():
    hist = [{"evaluations_total": e, "robust": r} for e, r in ((500, 0), (1000, 20), (1500, 60), (2000, 120))]
    assert search_cost_per_robust(hist) == pytest.approx(1000 / 100)  # last half: 1000 trials, 100 new robust
    assert search_cost_per_robust(None, trials=900, robust=30) == pytest.approx(30.0)
    assert search_cost_per_robust([{"evaluations_total": 10, "robust": 5}, {"evaluations_total": 20, "robust": 5}]) == math.inf
    assert search_cost_per_robust(None) == math.inf


def test_marginal_stop():
    class _S:
        spent = 0

        class archive:
            robust = np.zeros(10, bool)

    s, stop = _S(), MarginalStop(5.0)
    s.spent, s.archive.robust[:4] = 16, True  # 4 trials per new robust voxel: go on
    assert not stop(s, 100)
    s.spent, s.archive.robust[:6] = 30, True  # 14 trials for 2 more: 7 > 5, stop
    assert stop(s, 200) and stop.stopped_at == 200


@pytest.fixture(scope="module")
def box_case():
    """A core search on a small box and one augmentation of it (shared by the tests below)."""
    from qdgset.objects.augment import augment_mesh
    from qdgset.objects.prepare import prepare_augmented, prepare_object
    from qdgset.search.methods import build_search
    from qdgset.sim.trial import Evaluator

    core = prepare_object(trimesh.creation.box(extents=[0.04, 0.05, 0.06]), mass=0.2, name="box")
    res = build_search("approach-robust", Evaluator(core), budget=300, seed=1).run()
    aug = augment_mesh(core.mesh, 0, seed=1, key="box")
    aobj = prepare_augmented(aug.mesh, core.parts, aug.factors, aug.center, mass=0.2 * float(np.prod(aug.factors)),
                             name="box_aug000")
    rows = res.elite_rows()
    labels = {k: np.asarray(v)[rows] for k, v in res.samples["labels"].items()}
    return core, res, aug, aobj, res.samples["poses"][rows], labels


def _plan(box_case, variant, ev, **kw):
    core, res, aug, aobj, poses, labels = box_case
    return plan_transfer(poses, labels, factors=aug.factors, center=aug.center, gripper=ev.gripper, variant=variant,
                         core_mesh=core.mesh, mesh=aobj.mesh, collides=ev.collides, **kw)


def test_plan_selects_and_screens(box_case):
    from qdgset.sim.trial import Evaluator

    core, res, aug, aobj, poses, labels = box_case
    ev = Evaluator(aobj)
    paper = _plan(box_case, "paper", ev)
    assert len(paper) == len(poses) and paper.simulate.all() and paper.collision_queries == 0
    np.testing.assert_array_equal(paper.poses, transfer_poses(poses, aug.factors, aug.center, tcp_z=ev.gripper.tcp_z))
    robust = _plan(box_case, "robust+screen", ev)
    assert len(robust) == int(labels["robust"].sum()) and (robust.cls == 0).all()
    assert robust.collision_queries == len(robust)
    np.testing.assert_array_equal(~robust.simulate, ev.collides(robust.poses))  # screened = what the query rejects
    ranked = _plan(box_case, "ranked", ev, stop_cost=3.0)
    assert sorted(ranked.source.tolist()) == list(range(len(poses))) and np.all(np.diff(ranked.cls) >= 0)
    assert ranked.stop_cost == 3.0 and _plan(box_case, "robust", ev, stop_cost=3.0).stop_cost == math.inf


@pytest.mark.slow  # two transfers and searches on: about a minute on a busy machine; CI runs it
def test_run_transfer_accounts_for_every_pose_and_trial_and_is_deterministic(box_case):
    from qdgset.sim.trial import Evaluator

    core, res, aug, aobj, poses, labels = box_case
    out = []
    for _ in range(2):
        ev = Evaluator(aobj)
        plan = _plan(box_case, "ranked+centre+depth+screen+search", ev, stop_cost=6.0)
        result, summary = run_transfer(ev, "approach-robust", plan, budget=450, seed=3, threshold=5)
        out.append((result, summary))
    (r1, s1), (r2, s2) = out
    for key in ("poses", "trials", "generation"):
        np.testing.assert_array_equal(r1.samples[key], r2.samples[key])
    assert s1 == s2
    assert s1["variant"] == "ranked+centre+depth+screen+search" and s1["candidates"] == len(poses)
    pz, tz = s1["outcomes"]["poses"], s1["outcomes"]["trials"]
    assert set(pz) == set(CORE_CLASSES) and all(set(v) == set(OUTCOMES) for v in pz.values())
    assert sum(sum(v.values()) for v in pz.values()) == len(poses)  # every candidate somewhere
    assert sum(v["screened"] for v in pz.values()) == s1["screened"]
    assert sum(sum(v.values()) for v in tz.values()) == s1["transfer_trials"]  # every generation-0 trial somewhere
    assert s1["transferred"] == len(poses) - s1["screened"] - sum(v["not_transferred"] for v in pz.values())
    assert r1.counters.evaluations_total >= 450 > s1["transfer_trials"]  # searched on until the budget


@pytest.mark.slow  # two transfers: seconds each; CI runs it
def test_paper_variant_is_the_old_transfer(box_case):
    """``paper`` evaluates the pad-centre mapping of the whole success archive once and stops,
    exactly as before variants existed (run_object_search with the mapped poses)."""
    from qdgset.pipeline.searching import run_object_search
    from qdgset.sim.trial import Evaluator

    core, res, aug, aobj, poses, labels = box_case
    ev = Evaluator(aobj)
    result, summary = run_transfer(ev, "approach-robust", _plan(box_case, "paper", ev), budget=0, seed=2, threshold=5)
    Q = transfer_poses(poses, aug.factors, aug.center, tcp_z=ev.gripper.tcp_z)
    old = run_object_search(Evaluator(aobj), "approach-robust", budget=max(1, len(Q) * 4), seed=2, initial_poses=Q)
    for key in ("poses", "trials"):
        np.testing.assert_array_equal(result.samples[key], old.samples[key])
    for key, v in old.samples["labels"].items():
        np.testing.assert_array_equal(result.samples["labels"][key], v)
    assert summary["transferred"] == len(poses) and summary["transfer_trials"] == old.counters.evaluations_total


@pytest.mark.slow  # worker processes: seconds each; CI runs it
def test_default_transfer_same_files_whatever_the_worker_count(tmp_path, boxes):
    """The default variant through ``qdgset generate``: one seed gives the same catalog rows and
    grasp-file contents in-process and with two worker processes (one worker process against
    in-process: ``tests/pipeline/test_generate.py::test_same_seed_same_dataset_other_seed_differs``)."""
    from qdgset.pipeline.config import load_config
    from qdgset.pipeline.runner import generate

    from .conftest import assert_same_dataset, write_toml

    (boxes / "box_c.obj").unlink()
    cfg = load_config(write_toml(tmp_path / "job.toml", boxes, k=1))
    assert cfg.transfer_variant == variant_name(DEFAULT_VARIANT)
    outs = []
    for workers in (0, 2):
        out = tmp_path / f"w{workers}"
        generate(cfg, out, progress=False, quiet=True, workers=workers)
        outs.append(out)
    for other in outs[1:]:
        assert_same_dataset(outs[0], other)
    from qdgset.dataset.catalog import open_catalog

    with open_catalog(outs[0]) as cat:
        for r in cat.objects(kind="augmented"):
            tr = r.extra["transfer"]
            assert r.status == "done" and tr["variant"] == variant_name(DEFAULT_VARIANT)
            assert r.evaluations >= cfg.budget  # searched on until the augmentation's budget (the core's)
