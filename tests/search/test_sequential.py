"""The search under the sequential robust label (qdg-shake@4, docs/protocols.md "The robust label")."""

from __future__ import annotations

import json

import numpy as np

from qdgset.search.archive import GridArchive
from qdgset.search.loop import retrial_labels
from qdgset.search.methods import DEFAULT_METHOD, build_search
from qdgset.sim.label import ROBUST, RobustRule


def _run(ev, method=DEFAULT_METHOD, budget=600, seed=0, batch_size=100, **kw):
    return build_search(method, ev, budget=budget, seed=seed, batch_size=batch_size, **kw).run()


def test_every_robust_grasp_passed_the_test_and_the_retrials_are_counted(box_evaluator_seq):
    ev = box_evaluator_seq
    res = _run(ev, budget=800)
    lab = res.samples["labels"]
    rule = RobustRule.from_json(res.robust_label)  # the object's prior the search ended with
    tested = lab["dr_trials"] > 0
    rob = lab["robust"] == 1
    assert tested.any() and rob.any()
    assert np.all(rule.status(lab["dr_holds"][rob], lab["dr_trials"][rob]) == ROBUST)
    assert np.all(lab["dr_trials"] <= rule.trials_cap) and np.all(lab["fitness"][rob] == 2)
    # a test that lost a re-trial stops there or soon after: most end at their first drop
    dropped = tested & ~rob
    assert np.mean(lab["dr_holds"][dropped] == lab["dr_trials"][dropped] - 1) > 0.8
    c = res.counters
    assert c.dr_retrials + c.final_dr_retrials == int(lab["dr_trials"].sum())
    assert c.evaluations_total == int(res.samples["trials"].sum())


def test_stopping_when_decided_gives_the_labels_of_the_full_test(box_evaluator_seq):
    """Stopping each grasp's re-trials when its test is decided changes no label: running all of
    them and reading them in order gives the same decisions (re-trial j's noise is the same)."""
    ev = box_evaluator_seq
    res = _run(ev, budget=400)
    lab = res.samples["labels"]
    poses = res.samples["poses"][np.flatnonzero(lab["fitness"] == 2)[:40]]
    k = ev.label_rule.trials_cap
    early = retrial_labels(ev, poses, 5, k, early_exit=True)
    full = retrial_labels(ev, poses, 5, k, early_exit=False)
    np.testing.assert_array_equal(early["robust"], full["robust"])
    assert early["dr_trials"].sum() < full["dr_trials"].sum()


def test_the_objects_prior_labels_every_robust_grasp_and_is_recorded(box_evaluator_seq):
    """After the search, every grasp labelled robust is robust under the object's own prior (fitted
    to all the search's re-trials), its estimates come from that prior, and the record says so."""
    ev = box_evaluator_seq
    res = _run(ev, budget=800)
    rule = RobustRule.from_json(res.robust_label)
    lab = res.samples["labels"]
    tested = lab["dr_trials"] > 0
    assert tested.sum() >= 30 and rule.prior_source == f"object ({int(tested.sum())} grasps)"
    assert (rule.prior_a, rule.prior_b) != tuple(ev.protocol.robust_prior)
    np.testing.assert_allclose(lab["hold_estimate"][tested], rule.estimate(lab["dr_holds"], lab["dr_trials"])[tested])
    assert np.isnan(lab["hold_estimate"][~tested]).all() and np.isnan(lab["hold_lower"][~tested]).all()
    assert np.all(lab["hold_lower"][tested] < lab["hold_estimate"][tested])
    rob = lab["robust"] == 1
    assert np.all(rule.posterior(lab["dr_holds"][rob], lab["dr_trials"][rob]) >= rule.confidence)
    assert np.all(res.samples["trials"] == 1 + lab["dr_trials"])  # the settling re-trials are counted
    assert res.counters.evaluations_total == int(res.samples["trials"].sum())
    cells = res.archive.elites()
    np.testing.assert_allclose(res.archive.estimate[cells], lab["hold_estimate"][res.archive.sample[cells]], equal_nan=True)
    assert json.loads(res.robust_label)["kind"] == "bayes"


def test_same_seed_same_search(box_evaluator_seq):
    a = _run(box_evaluator_seq, budget=400, seed=2)
    b = _run(box_evaluator_seq, budget=400, seed=2)
    for k in a.samples["labels"]:
        np.testing.assert_array_equal(a.samples["labels"][k], b.samples["labels"][k])
    assert a.robust_label == b.robust_label


def test_archive_ranks_by_the_hold_estimate_not_one_lucky_run():
    """Two successes with fitness 2 in one cell, neither certified: one held its only re-trial
    (quality 1.0), the other 9 of 10 then dropped (0.9). Ranked by quality the lucky one wins; ranked
    by the hold estimate (what the search uses under a sequential label) the tested one does."""
    rule = RobustRule(kind="bayes", prior_a=3.1, prior_b=1.4, max_trials=15)
    h, n = np.array([1, 9]), np.array([1, 10])
    labels = {"valid": np.ones(2, bool), "success": np.ones(2, bool), "fitness": np.full(2, 2), "robust": np.zeros(2, bool),
              "quality": h / n, "hold_estimate": rule.estimate(h, n)}
    poses = np.repeat(np.eye(4)[None], 2, axis=0)
    for rank, winner in (("quality", 0), ("estimate", 1)):
        arch = GridArchive(np.zeros(3), 0.1, 0, rank=rank)
        arch.add(poses, labels, np.random.default_rng(0))
        c = arch.index_of(np.zeros((1, 3)))[0]
        assert arch.quality[c] == labels["quality"][winner], rank
