from __future__ import annotations

import numpy as np
import pytest

from qdgset.errors import ConfigError
from qdgset.grippers import panda
from qdgset.grippers.spec import panda_spec
from qdgset.search.archive import NEW, OUTSIDE, REJECTED, REPLACED, GridArchive


def _lab(n, **kw):
    base = {"valid": np.ones(n, bool), "success": np.zeros(n, bool), "fitness": np.zeros(n, np.int8),
            "robust": np.zeros(n, bool), "quality": np.full(n, np.nan)}
    for k, v in kw.items():
        base[k] = np.asarray(v)
    return base


def _poses(points):
    T = np.tile(np.eye(4), (len(points), 1, 1))
    T[:, :3, 3] = points
    return T


def test_grid_size_from_object(box_obj):
    a = GridArchive.for_object(box_obj, 7, reach=panda_spec().fingertip_z)
    side = 0.10 + 2 * panda.FINGERTIP_Z + 0.02
    assert a.dims == int(np.ceil(side / 0.01 - 1e-9))
    assert a.side >= side
    assert np.allclose(a.center, box_obj.center)


def test_outside_is_rejected_not_clamped():
    a = GridArchive(np.zeros(3), 0.1, 2, cell_size=0.01)
    assert a.dims == 10
    lo, hi = a.lower, a.lower + a.side
    pts = np.array([lo, hi - 1e-9, hi, hi + 0.001, lo - 1e-9, [0, 0, np.nan], [0.0, 0.0, 0.0]])
    idx = a.index_of(pts)
    assert idx[0] == 0
    assert idx[1] == a.cells - 1
    assert list(idx[2:6]) == [-1, -1, -1, -1]
    assert idx[6] >= 0
    st = a.add(_poses(pts), _lab(len(pts)), np.random.default_rng(0))
    assert list(st.status[2:6]) == [OUTSIDE] * 4
    assert np.allclose(a.cell_centers(a.index_of(np.array([[0.001, 0.001, 0.001]]))), 0.005)


def test_insertion_rules():
    a = GridArchive(np.zeros(3), 0.1, 1, cell_size=0.01)
    rng = np.random.default_rng(0)
    p = _poses([[0.001, 0.001, 0.001]])
    assert a.add(p, _lab(1, valid=[False]), rng).status[0] == REJECTED  # invalid never enters
    assert a.stats().filled == 0
    assert a.add(p, _lab(1), rng, genomes=np.array([[0.1]])).status[0] == NEW
    r = a.add(p, _lab(1, success=[True], fitness=[0]), rng, genomes=np.array([[0.2]]))
    assert r.status[0] == REPLACED and r.new_success[0]
    assert a.add(p, _lab(1), rng).status[0] == REJECTED  # non-success never replaces a success
    assert a.add(p, _lab(1, success=[True], fitness=[1]), rng, genomes=np.array([[0.3]])).status[0] == REPLACED
    assert a.add(p, _lab(1, success=[True], fitness=[1]), rng).status[0] == REJECTED  # tie keeps the incumbent
    assert a.add(p, _lab(1, success=[True], fitness=[0]), rng).status[0] == REJECTED
    r = a.add(p, _lab(1, success=[True], fitness=[2], robust=[True], quality=[1.0]), rng, genomes=np.array([[0.4]]))
    assert r.status[0] == REPLACED and r.new_robust[0] and not r.new_success[0]
    c = a.index_of(p[:, :3, 3])[0]
    assert a.genome[c, 0] == 0.4 and a.robust[c] and a.fitness[c] == 2
    st = a.stats()
    assert (st.filled, st.successful, st.robust, st.qd_score) == (1, 1, 1, 3.0)


def test_quality_breaks_success_ties():
    a = GridArchive(np.zeros(3), 0.1, 1)
    rng = np.random.default_rng(0)
    p = _poses([[0.0, 0.0, 0.0]])
    a.add(p, _lab(1, success=[True], fitness=[2], quality=[1 / 3]), rng)
    assert a.add(p, _lab(1, success=[True], fitness=[2], quality=[np.nan]), rng).status[0] == REJECTED
    assert a.add(p, _lab(1, success=[True], fitness=[2], quality=[2 / 3]), rng).status[0] == REPLACED


def test_non_success_coin_is_deterministic_and_fair():
    def run(seed):
        a = GridArchive(np.zeros(3), 0.1, 1)
        p = _poses(np.zeros((2000, 3)))
        return a.add(p, _lab(2000), np.random.default_rng(seed)).status

    s1, s2 = run(5), run(5)
    assert np.array_equal(s1, s2)
    assert s1[0] == NEW
    frac = (s1[1:] == REPLACED).mean()
    assert 0.45 < frac < 0.55
    assert not np.array_equal(s1, run(6))


def test_batch_equals_one_by_one():
    rng = np.random.default_rng(3)
    n = 300
    pts = rng.uniform(-0.02, 0.02, (n, 3))
    succ = rng.random(n) < 0.4
    lab = _lab(n, success=succ, fitness=np.where(succ, rng.integers(0, 3, n), 0), valid=rng.random(n) < 0.9)
    lab["robust"] = (lab["fitness"] == 2) & (rng.random(n) < 0.5)
    lab["quality"] = np.where(succ, rng.integers(0, 4, n) / 3, np.nan)
    a = GridArchive(np.zeros(3), 0.1, 1)
    a.add(_poses(pts), lab, np.random.default_rng(9), genomes=np.arange(n, dtype=float)[:, None])
    b = GridArchive(np.zeros(3), 0.1, 1)
    r = np.random.default_rng(9)
    coins = r.random(n)  # the batch draws one coin per row up front
    for i in range(n):
        class FixedRng:
            def random(self, m, c=coins[i]):
                return np.array([c])
        b.add(_poses(pts[i : i + 1]), {k: v[i : i + 1] for k, v in lab.items()}, FixedRng(), genomes=np.array([[float(i)]]))
    assert np.array_equal(a.occupied, b.occupied)
    assert np.array_equal(a.genome[a.occupied], b.genome[b.occupied])


def test_bad_grid():
    with pytest.raises(ConfigError):
        GridArchive(np.zeros(3), 0.0, 1)
