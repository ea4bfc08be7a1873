"""Hands in the search (docs/method.md, "Hands in the search"): the synergy gene's equal shares,
the genes a hand adds, the configuration travelling with the pose, and every method on a hand
(skipped where /work/shared/hands is absent)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from qdgset.grippers.hand import load_hand
from qdgset.objects.prepare import prepare_object
from qdgset.search.baselines import SAMPLERS, make_sampler
from qdgset.search.methods import METHODS, build_search
from qdgset.search.spaces import SPACES, gene_of_synergy, make_space, synergy_of_gene
from qdgset.sim.hand_trial import HandEvaluator

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hands_helpers import hand_yaml  # noqa: E402


def test_synergy_gene_gives_equal_shares():
    g = np.linspace(-1, 1, 400_001)
    counts = np.bincount(synergy_of_gene(g, 4), minlength=4)
    assert counts.min() >= 99_999 and counts.max() <= 100_001  # not half shares at the ends
    assert synergy_of_gene(np.array([-1.0, 1.0, 5.0]), 4).tolist() == [0, 3, 3]
    np.testing.assert_array_equal(synergy_of_gene(gene_of_synergy(np.arange(4), 4), 4), np.arange(4))


@pytest.fixture(scope="module")
def barrett(tmp_path_factory):
    hand = load_hand(hand_yaml("barrett_bh280", tmp_path_factory.mktemp("b")))
    obj = prepare_object(trimesh.creation.box(extents=(0.04, 0.05, 0.06)), mass=0.1, name="box")
    return hand, HandEvaluator(obj, hand)


def test_hand_geometry_for_the_search(barrett):
    hand, ev = barrett
    assert hand.hand_genes == ("synergy", "spread")
    assert hand.palm_z == 0.0 and 0.05 < hand.fingertip_z == hand.reach < 0.2 and hand.max_opening == hand.span
    assert hand.acronym_type == "barrett_bh280" and len(hand.digest) == 16


@pytest.mark.parametrize("name", list(SPACES))
def test_spaces_add_the_hand_genes_and_assign(barrett, name):
    hand, ev = barrett
    space = make_space(name, ev.obj, gripper=hand, engine=ev)
    assert space.genes[-2:] == ("synergy", "spread") and space.dim == len(SPACES[name].genes) + 2
    g = space.random(50, np.random.default_rng(0))
    poses, ok = space.to_poses(g)
    syn, spread = ev.configuration(poses[ok])
    np.testing.assert_array_equal(syn, 0)  # Barrett: one synergy
    lo, hi = hand.ranges[hand.joints.index("bh_j11_joint")]
    assert np.all((spread >= lo) & (spread <= hi)) and np.ptp(spread) > 0.5 * (hi - lo)
    back = space.from_poses(poses[ok])
    np.testing.assert_allclose(back[:, -1], g[ok, -1], atol=1e-9)  # the spread gene comes back


@pytest.mark.parametrize("name", SAMPLERS)
def test_samplers_draw_a_configuration(barrett, name):
    hand, ev = barrett
    sample = make_sampler(name, ev.obj, center=ev.obj.center, side=0.3, gripper=hand, engine=ev)
    poses, ok = sample(20, np.random.default_rng(1))
    syn, spread = ev.configuration(poses[ok])
    assert len(syn) == ok.sum() and np.all(np.isfinite(spread))


def test_a_search_without_an_engine_for_the_synergy_is_refused(barrett):
    hand, ev = barrett
    with pytest.raises(Exception, match="needs its trial engine"):
        make_space("approach", ev.obj, gripper=hand)


@pytest.mark.slow
@pytest.mark.parametrize("method", sorted(METHODS))
def test_every_method_runs_with_a_hand(barrett, method):
    hand, ev = barrett
    r = build_search(method, ev, budget=30, batch_size=15, init_size=15, seed=0).run()
    assert r.counters.evaluations_total >= 15
    rows = r.output_rows("all")
    rec = ev.joint_record(r.samples["poses"][rows])  # every simulated pose has its configuration
    assert rec["grasp_qpos"].shape == (len(rows), len(hand.joints)) and np.isfinite(rec["grasp_qpos"]).all()
