"""The robust label's rules (qdgset.sim.label): k of k as before, and the sequential Bayesian label."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import beta

from qdgset.errors import ConfigError
from qdgset.sim.label import NOT_ROBUST, ROBUST, UNDECIDED, RobustRule, fit_prior, rule_from_record
from qdgset.sim.protocol import DEFAULT_PROTOCOL, QDG_SHAKE_3, QDG_SHAKE_4, Protocol, get_protocol, with_label


def test_k_of_k_is_the_first_k_retrials():
    rng = np.random.default_rng(0)
    holds = rng.random((500, 10)) < 0.8
    for k in (1, 3, 5):
        robust, _ = RobustRule(kind="k-of-k", k=k).decide(holds)
        np.testing.assert_array_equal(robust, holds[:, :k].all(axis=1))
    # fewer re-trials run than k: those run must all hold (qdgset's --dr 1 always meant that)
    np.testing.assert_array_equal(RobustRule(kind="k-of-k", k=3).decide(holds[:, :1])[0], holds[:, 0])


def test_sequential_label_a_clear_drop_costs_one_retrial_a_clear_hold_the_fewest():
    r = RobustRule(kind="bayes", p0=0.8, confidence=0.9, max_trials=10)
    assert r.status(np.array([0]), np.array([1]))[0] == NOT_ROBUST  # one drop in one: decided
    n = r.min_trials
    assert r.status(np.array([n]), np.array([n]))[0] == ROBUST
    assert r.status(np.array([n - 1]), np.array([n - 1]))[0] == UNDECIDED
    # the fewest the confidence allows: Jeffreys posterior after n holds of n reaches 0.9, not after n - 1
    assert beta.sf(0.8, 0.5 + n, 0.5) >= 0.9 > beta.sf(0.8, 0.5 + n - 1, 0.5)
    robust, took = r.decide(np.array([[True] * 10, [False] + [True] * 9, [True] * 3 + [False] + [True] * 6]))
    assert robust.tolist() == [True, False, False] and took.tolist() == [n, 1, 4]


def test_every_robust_decision_has_the_stated_posterior():
    for p0, c in ((0.8, 0.9), (0.7, 0.95), (0.9, 0.8)):
        r = RobustRule(kind="bayes", p0=p0, confidence=c, max_trials=25, futility=0.0)
        t = r._table
        for n in range(t.shape[0]):
            for h in range(n + 1):
                if t[n, h] == ROBUST:
                    assert beta.sf(p0, 0.5 + h, 0.5 + n - h) >= c


def test_stopping_early_gives_the_labels_of_the_whole_test():
    """Curtailment and the futility stop end a test early; the label must be what the test would
    give reading the same re-trials one by one up to its cap."""
    rng = np.random.default_rng(1)
    r = RobustRule(kind="bayes", max_trials=20, futility=0.02)
    p = rng.uniform(0.3, 1.0, 2000)
    holds = rng.random((2000, 20)) < p[:, None]
    robust, took = r.decide(holds)
    for i in range(2000):
        h = n = 0
        for j in range(20):
            h += holds[i, j]
            n += 1
            st = r.status(np.array([h]), np.array([n]))[0]
            if st != UNDECIDED:
                break
        assert (st == ROBUST) == robust[i] and n == took[i]


def test_the_label_holds_on_retest_in_a_population_of_lucky_grasps():
    """The winner's curse: many grasps with hold probabilities spread over [0.4, 1], each labelled
    from its own re-trials. Of those labelled robust, k = 3 keeps many below 0.8; @4's sequential
    label keeps at least its confidence above 0.8, and a flat-prior label that stops at 6 of 6
    would not (the prior must fit the grasps a search proposes, docs/protocols.md)."""
    rng = np.random.default_rng(2)
    p = rng.uniform(0.4, 1.0, 20000)
    holds = rng.random((20000, 15)) < p[:, None]
    kofk = RobustRule(kind="k-of-k", k=3).decide(holds)[0]
    seq = QDG_SHAKE_4.label_rule().decide(holds)[0]
    jeffreys = RobustRule(kind="bayes", max_trials=15).decide(holds)[0]
    assert (p[kofk] >= 0.8).mean() < 0.65
    assert (p[seq] >= 0.8).mean() >= 0.9
    assert (p[jeffreys] >= 0.8).mean() < 0.85


def test_fit_prior_recovers_a_population_and_ignores_the_stopping_rule():
    rng = np.random.default_rng(3)
    p = rng.beta(2.0, 1.0, 4000)
    holds = rng.random((4000, 15)) < p[:, None]
    _, took = QDG_SHAKE_4.label_rule().decide(holds)  # stopped early, most at their first drop
    h = np.array([holds[i, : took[i]].sum() for i in range(4000)])
    a, b, used = fit_prior(h, took, (3.1, 1.4))
    # the mean; the strength no less than the protocol prior's (4.5 here against the population's 3)
    assert used == 4000 and abs(a / (a + b) - 2 / 3) < 0.05 and 4.5 - 1e-6 <= a + b <= 30.0
    # one re-trial per grasp (every test stopped at once) still gives the mean, and a bounded strength
    one = rng.random(4000) < p
    a1, b1, _ = fit_prior(one.astype(int), np.ones(4000), (3.1, 1.4))
    assert abs(a1 / (a1 + b1) - 2 / 3) < 0.03 and a1 + b1 <= 30.0 + 1e-6
    # near-identical grasps (all hold 72% of the time, 5 re-trials each): a strong prior, never a point
    same = (rng.random((4000, 5)) < 0.72).sum(axis=1)
    a2, b2, _ = fit_prior(same, np.full(4000, 5), (3.1, 1.4))
    assert a2 + b2 == pytest.approx(30.0, rel=1e-3) and abs(a2 / (a2 + b2) - 0.72) < 0.02
    assert fit_prior(h, took, (3.1, 1.4)) == (a, b, used)  # deterministic
    assert fit_prior(h[:10], took[:10], (3.1, 1.4)) == (3.1, 1.4, 10)  # too few grasps: the fallback
    r = QDG_SHAKE_4.label_rule().with_prior(a, b, "object (4000 grasps)")
    np.testing.assert_allclose(r.estimate(h, took), (a + h) / (a + b + took))
    assert RobustRule.from_json(r.to_json()) == r and "from object (4000 grasps)" in r.id
    # an object's prior may put "robust" out of reach within the cap: a finding, not an error
    hopeless = QDG_SHAKE_4.label_rule().with_prior(20.0, 8.0, "object (600 grasps)")
    assert hopeless.min_trials > hopeless.max_trials
    assert (hopeless.status(np.array([1]), np.array([1])) == NOT_ROBUST).all()


def test_estimate_and_lower_bound():
    r = RobustRule(kind="bayes")
    h, n = np.array([0, 3, 6, 0]), np.array([1, 3, 6, 0])
    np.testing.assert_allclose(r.estimate(h, n)[:3], (h[:3] + 0.5) / (n[:3] + 1.0))
    assert np.isnan(r.estimate(h, n)[3]) and np.isnan(r.lower(h, n)[3])
    lo = r.lower(h, n)[:3]
    assert (lo < r.estimate(h, n)[:3]).all()
    np.testing.assert_allclose(lo, beta.ppf(0.1, 0.5 + h[:3], 0.5 + n[:3] - h[:3]))


@pytest.mark.parametrize("kw", [{"p0": 0.0}, {"p0": 1.0}, {"confidence": 1.5}, {"confidence": -0.1}, {"p0": float("nan")},
                                {"prior_a": 0.0}, {"max_trials": 0}, {"max_trials": 3}])
def test_bad_settings_are_one_clear_error(kw):
    with pytest.raises(ConfigError):
        RobustRule(kind="bayes", **kw)


def test_with_label_checks_p0_and_confidence():
    assert with_label(DEFAULT_PROTOCOL, 0.7, 0.95).label_rule().p0 == 0.7
    for bad in ((1.2, None), (None, 0.0), (0.0, 0.5)):
        with pytest.raises(ConfigError):
            with_label(DEFAULT_PROTOCOL, *bad)
    with pytest.raises(ConfigError, match="k of k"):
        with_label("qdg-shake@3", 0.7)


def test_protocol_records():
    """@1-@3 keep their settings JSON exactly (no label keys: k of k); @4 records its label; both
    read back; the default is @4, @3's trial bit for bit with the sequential label."""
    assert "robust_rule" not in json.loads(QDG_SHAKE_3.to_json())
    d = json.loads(QDG_SHAKE_4.to_json())
    assert d["robust_rule"] == "bayes" and d["robust_p0"] == 0.8 and d["robust_confidence"] == 0.9
    assert QDG_SHAKE_4.label_rule().min_trials == 11 and QDG_SHAKE_4.dr_trials == QDG_SHAKE_4.robust_max_trials
    assert Protocol.from_json(QDG_SHAKE_4.to_json()) == QDG_SHAKE_4
    assert Protocol.from_json(QDG_SHAKE_3.to_json()) == QDG_SHAKE_3
    assert get_protocol(DEFAULT_PROTOCOL) is QDG_SHAKE_4
    trial = {k: v for k, v in d.items() if not k.startswith("robust_") and k not in ("version", "dr_trials")}
    assert trial == {k: v for k, v in json.loads(QDG_SHAKE_3.to_json()).items() if k not in ("version", "dr_trials")}


def test_old_records_read_as_k_of_k():
    assert rule_from_record(None, 3) == RobustRule(kind="k-of-k", k=3)
    r = QDG_SHAKE_4.label_rule()
    assert rule_from_record(r.to_json(), 3) == r
    with pytest.raises(ConfigError):
        rule_from_record("{not json", 3)
