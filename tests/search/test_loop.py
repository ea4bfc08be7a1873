from __future__ import annotations

import numpy as np
import pytest

from qdgset.errors import ConfigError
from qdgset.search.methods import DEFAULT_METHOD, METHODS, build_search, get_method


def _run(ev, method, budget=300, seed=0, batch_size=100, **kw):
    return build_search(method, ev, budget=budget, seed=seed, batch_size=batch_size, **kw).run()


def _check_accounting(res):
    c = res.counters
    s = res.samples
    lab = s["labels"]
    assert c.evaluations_total == int(s["trials"].sum())
    assert c.evaluations_total == c.nominal_trials + c.dr_retrials + c.final_dr_retrials
    assert c.nominal_trials == len(s["trials"])
    assert c.evaluations_valid_first == int(lab["valid"].sum())
    assert np.all(s["trials"] == 1 + lab["dr_trials"])
    # label implications
    assert np.all(lab["robust"] <= lab["success"]) and np.all(lab["success"] <= lab["touched"]) and np.all(lab["touched"] <= lab["valid"])
    assert np.all(lab["fitness"][lab["robust"] == 1] == 2)
    # the archive agrees with the log
    a = res.archive
    cells = a.elites()
    rows = a.sample[cells]
    assert np.array_equal(a.success[cells], lab["success"][rows].astype(bool))
    assert np.array_equal(a.robust[cells], lab["robust"][rows].astype(bool))
    assert np.allclose(a.pose[cells], s["poses"][rows])
    assert np.array_equal(a.index_of(s["poses"][rows, :3, 3]), cells)
    st = a.stats()
    assert st.robust == int(lab["robust"][res.elite_rows()].sum())


def test_contact_me_scs_budget_and_accounting(box_evaluator):
    res = _run(box_evaluator, "contact-me-scs", budget=400)
    _check_accounting(res)
    c = res.counters
    assert 400 <= c.evaluations_total <= 400 + 3 * 100  # the last generation may overshoot by re-trials
    assert res.archive.stats().successful > 0
    assert res.history[-1].evaluations_total == c.evaluations_total
    assert res.history[0].generation == 0


@pytest.mark.parametrize("method", [DEFAULT_METHOD, "contact-curious", "contact-bandit"])
def test_same_seed_same_output(box_evaluator, method):
    a = _run(box_evaluator, method, budget=200, seed=3, batch_size=50)
    b = _run(box_evaluator, method, budget=200, seed=3, batch_size=50)
    assert np.array_equal(a.samples["poses"], b.samples["poses"])
    for k in a.samples["labels"]:
        assert np.array_equal(a.samples["labels"][k], b.samples["labels"][k], equal_nan=True)
    assert np.array_equal(a.archive.sample, b.archive.sample)
    assert a.counters.as_dict() == b.counters.as_dict()
    c = _run(box_evaluator, method, budget=200, seed=4, batch_size=50)
    assert not np.array_equal(a.samples["poses"][:50], c.samples["poses"][:50])


@pytest.mark.parametrize("policy", ["success", "fit2", "lazy"])
def test_dr_policies(box_evaluator, policy):
    res = _run(box_evaluator, "contact-me-scs", budget=250, dr_policy=policy)
    _check_accounting(res)
    lab = res.samples["labels"]
    succ = lab["success"] == 1
    if policy == "success":
        assert np.all(lab["dr_trials"][succ] == 3)
    else:
        assert np.all(lab["dr_trials"][lab["fitness"] < 2] == 0)
        if policy == "fit2":
            assert np.all(lab["dr_trials"][(lab["fitness"] == 2) & succ] == 3)
    # every fitness-2 elite has its re-trials, so its robust label is exact
    rows = res.elite_rows()
    f2 = rows[lab["fitness"][rows] == 2]
    assert np.all(lab["dr_trials"][f2] == 3)


def test_final_dr_pass_reuses_retrials(box_evaluator):
    res = _run(box_evaluator, "contact-me-scs", budget=300, final_dr=5)
    _check_accounting(res)
    rows = res.elite_rows()
    lab = res.samples["labels"]
    assert np.all(lab["dr_trials"][rows] == 5)
    q = lab["quality"][rows]
    assert np.allclose(q, lab["dr_holds"][rows] / 5)
    c = res.counters
    assert c.final_dr_retrials == 2 * len(rows)  # 3 of the 5 were run during the search
    assert c.evaluations_total <= 300 + 3 * 100


@pytest.mark.parametrize("method", ["uniform", "surface-normal", "antipodal", "polar", "raw-me-scs", "antipodal-me-scs", "approach-me-rand", "contact-random"])
def test_every_method_runs(box_evaluator, method):
    res = _run(box_evaluator, method, budget=120, batch_size=60)
    _check_accounting(res)
    assert res.counters.evaluations_total >= 120
    spec = get_method(method)
    if spec.kind == "sampler":
        assert np.isnan(res.samples["genomes"]).all() or res.samples["genomes"].shape[1] == 0


def test_skip_robust_cells_never_simulates_into_robust_cells(box_evaluator):
    res = _run(box_evaluator, "contact-lazy", budget=500)
    _check_accounting(res)
    s = res.samples
    a = res.archive
    cells = a.index_of(s["poses"][:, :3, 3])
    # when a sample was simulated, its cell's elite at that time was not robust: the robust elite
    # of each cell is the first robust sample of that cell
    for c in np.unique(cells[s["labels"]["robust"] == 1]):
        rows = np.flatnonzero(cells == c)
        first = rows[s["labels"]["robust"][rows] == 1][0]
        later = rows[rows > first]
        assert np.all(s["generation"][later] == s["generation"][first])  # only within the same batch


def test_initial_population_hook(box_evaluator):
    src = _run(box_evaluator, "contact-me-scs", budget=200)
    rows = src.elite_rows()
    g = src.samples["genomes"][rows]
    res = build_search("contact-me-scs", box_evaluator, budget=10_000, seed=1, initial_genomes=g, stop_after_initial=True).run()
    assert res.counters.nominal_trials == len(rows)
    assert res.archive.stats().successful == src.archive.stats().successful  # same object, same genomes
    poses = src.samples["poses"][rows]
    res2 = build_search("contact-me-scs", box_evaluator, budget=10_000, seed=1, initial_poses=poses, stop_after_initial=True).run()
    assert np.allclose(res2.samples["poses"], poses)
    assert res2.archive.stats().successful == len(rows)
    # poses got genomes from the inverse map, so they can be parents
    assert (~np.isnan(res2.samples["genomes"]).any(axis=1)).mean() > 0.8
    with pytest.raises(ConfigError):
        build_search("uniform", box_evaluator, initial_genomes=g)


def test_an_initial_population_larger_than_the_budget_stops_within_it(box_evaluator):
    """Regression: a prior's or a transfer's initial population was simulated in full whatever the
    budget (a --budget 600 search with a prior ran 1,379 trials). Now no slice of it holds more
    proposals than trials are left, and none starts once the budget is spent."""
    from qdgset.search.spaces import make_space

    space = make_space(get_method(DEFAULT_METHOD).space, box_evaluator.obj, gripper=box_evaluator.gripper)
    g = space.random(400, np.random.default_rng(5))
    res = build_search(DEFAULT_METHOD, box_evaluator, budget=150, seed=0, initial_genomes=g).run()
    c = res.counters
    _check_accounting(res)
    assert c.nominal_trials <= 150 < 400
    # at most the last slice's re-trials beyond the budget (each proposal: a nominal trial and k re-trials)
    assert c.evaluations_total <= 150 + box_evaluator.robust_k * 100
    # a population that fits is simulated in full, as before
    full = build_search(DEFAULT_METHOD, box_evaluator, budget=10_000, seed=0, initial_genomes=g[:120],
                        stop_after_initial=True).run()
    c = full.counters
    assert c.nominal_trials + c.dropped_no_pose + c.dropped_outside + c.dropped_robust_cell == 120


def test_unknown_names(box_evaluator):
    with pytest.raises(ConfigError):
        get_method("nope")
    with pytest.raises(ConfigError):
        build_search("contact-me-scs", box_evaluator, dr_policy="sometimes")
    assert get_method("default").name in METHODS


def test_retrial_labels_match_evaluate(box_evaluator):
    from qdgset.search.loop import retrial_labels

    res = _run(box_evaluator, "contact-me-scs", budget=300, dr_policy="fit2")
    lab = res.samples["labels"]
    rows = np.flatnonzero(lab["fitness"] == 2)[:20]
    assert len(rows) >= 5
    poses = res.samples["poses"][rows]
    fast = retrial_labels(box_evaluator, poses, 0, 3)
    ref = box_evaluator.evaluate(poses, seed=0, dr_trials=3).labels()
    for key in ("robust", "quality", "dr_holds", "dr_trials"):
        assert np.array_equal(np.asarray(fast[key], float), np.asarray(ref[key], float)), key



def test_evaluation_slices_do_not_change_results(box_evaluator):
    a = build_search("contact-curious", box_evaluator, budget=200, seed=5, batch_size=100).run()
    s = build_search("contact-curious", box_evaluator, budget=200, seed=5, batch_size=100)
    s.settings.eval_chunk = 7
    b = s.run()
    assert np.array_equal(a.samples["poses"], b.samples["poses"])
    for k in a.samples["labels"]:
        assert np.array_equal(a.samples["labels"][k], b.samples["labels"][k], equal_nan=True)


def test_early_exit_retrials_keep_the_robust_labels(box_evaluator):
    from qdgset.search.loop import retrial_labels

    res = _run(box_evaluator, "contact-me-scs", budget=300, dr_policy="fit2")
    lab = res.samples["labels"]
    rows = np.flatnonzero(lab["fitness"] == 2)[:30]
    poses = res.samples["poses"][rows]
    full = retrial_labels(box_evaluator, poses, 0, 3)
    lean = retrial_labels(box_evaluator, poses, 0, 3, early_exit=True)
    assert np.array_equal(full["robust"], lean["robust"])
    # a pose stops at its first drop: it ran one more re-trial than it held, or all of them
    assert np.all((lean["dr_trials"] == 3) | (lean["dr_trials"] == lean["dr_holds"] + 1))
    assert np.all(lean["dr_trials"][lean["robust"] == 1] == 3)
    assert lean["dr_trials"].sum() <= full["dr_trials"].sum()
    # re-trial j is the same whichever range asks for it
    one = box_evaluator.retrials(poses[:5], 0, 1, 2)[0][:, 0]
    assert np.array_equal(one, box_evaluator.retrials(poses[:5], 0, 3)[0][:, 2])


def test_lean_accounting_simulates_one_robust_grasp_per_voxel(box_evaluator):
    res = _run(box_evaluator, DEFAULT_METHOD, budget=600, batch_size=200)
    _check_accounting(res)
    s = res.samples
    cells = res.archive.index_of(s["poses"][:, :3, 3])
    rob = s["labels"]["robust"] == 1
    assert rob.sum() == res.archive.stats().robust > 0
    assert len(np.unique(cells[rob])) == rob.sum()
    # no simulation into a cell after it turned robust
    for c in np.unique(cells[rob]):
        rows = np.flatnonzero(cells == c)
        first = rows[rob[rows]][0]
        assert np.all(rows <= first) or np.all(s["generation"][rows[rows > first]] == s["generation"][first])


def test_robust_parent_selection():
    from qdgset.search.archive import GridArchive
    from qdgset.search.emitters import ParentSelector

    a = GridArchive(np.zeros(3), 0.1, 2, cell_size=0.01)
    a.occupied[:50] = True
    a.success[10:50] = True
    a.robust[40:50] = True
    a.genome[:50] = 0.0
    rng = np.random.default_rng(0)
    sel = ParentSelector("robust", robust_threshold=10)
    assert set(sel.select(a, 200, rng)) <= set(range(40, 50))
    a.robust[45:50] = False  # too few robust cells: the successful ones
    assert set(sel.select(a, 200, rng)) <= set(range(10, 50))
    a.success[:] = a.robust[:] = False  # none: every occupied cell
    assert len(set(sel.select(a, 500, rng))) > 40
    with pytest.raises(ConfigError):
        ParentSelector("best")


def test_a_mixed_in_sampler_gives_its_finds_genomes(box_evaluator):
    res = _run(box_evaluator, "approach-robust-polar", budget=500, batch_size=100)
    _check_accounting(res)
    s = res.samples
    assert res.emitter_names == ["robust-0.05", "polar"] and sum(res.emitter_pulls) > 0
    rows = s["emitter"] == 1
    assert rows.any()
    # the polar sampler's poses got approach-space genomes, so its finds can be parents
    assert (~np.isnan(s["genomes"][rows]).any(axis=1)).mean() > 0.5
    a = _run(box_evaluator, "approach-robust-polar", budget=300, batch_size=100, seed=4)
    b = _run(box_evaluator, "approach-robust-polar", budget=300, batch_size=100, seed=4)
    assert np.array_equal(a.samples["poses"], b.samples["poses"])
