"""qdg-hand@1 on the three shipped hands (skipped where /work/shared/hands is absent): physical cases
and determinism (docs/protocols.md, "Hands")."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from qdgset.grippers.hand import load_hand
from qdgset.objects.prepare import prepare_object
from qdgset.sim.engine import TrialEngine
from qdgset.sim.hand_trial import DEFAULT_HAND_PROTOCOL, QDG_HAND_1, QDG_HAND_2, HandEvaluator
from qdgset.sim.poses import object_qpos
from qdgset.sim.protocol import QDG_SHAKE_4

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hands_helpers import hand_yaml  # noqa: E402

NAMES = ["allegro_right", "leap_right", "barrett_bh280"]
#: Where each hand holds a 35-40 mm sphere in a power grasp (the object's centre in G, m) and with which synergy.
POWER = {"allegro_right": ((0.04, 0, 0.04), 0.035, "power"), "leap_right": ((0.04, 0, 0.04), 0.035, "power"),
         "barrett_bh280": ((0, 0, 0.045), 0.04, "all")}


@pytest.fixture(scope="module", params=NAMES)
def hand(request, tmp_path_factory):
    return load_hand(hand_yaml(request.param, tmp_path_factory.mktemp(request.param)))


def at(centre) -> np.ndarray:
    """T_object_handframe for an object whose frame sits at ``centre`` (G), axes aligned."""
    T = np.eye(4)
    T[:3, 3] = -np.asarray(centre, float)
    return T[None]


def run(hand, mesh, centre, synergy, *, mass=0.1, friction=1.0, **kw):
    ev = HandEvaluator(prepare_object(mesh, mass=mass, friction=friction, name="obj"), hand)
    return ev.evaluate(at(centre), [s.name for s in hand.synergies].index(synergy), dr_trials=0, **kw)


def test_sphere_held_in_a_power_grasp(hand):
    centre, r, syn = POWER[hand.name]
    res = run(hand, trimesh.creation.icosphere(radius=r, subdivisions=2), centre, syn)
    assert res.valid[0] and res.success[0] and res.fitness[0] == 2
    assert res.q_grasp.shape == (1, len(hand.joints))
    # the fingers came to rest before their commanded targets: the object stopped them
    moved = [hand.joints.index(j) for j in hand.synergy(syn).joints]
    assert np.any(np.abs(res.q_squeeze[0, moved] - res.q_grasp[0, moved]) > 0.1)


def test_the_resting_pose_is_recorded(hand):
    """joint_record's rest_transforms: T_object_G once the fingers closed on a caged sphere (the fingers
    push it while they close: the LEAP's 9 cm), a rigid transform at which the hand at its resting
    joints touches the object without cutting into it (where at the start pose it would); NaN for a
    pose never simulated."""
    centre, r, syn = POWER[hand.name]
    ev = HandEvaluator(prepare_object(trimesh.creation.icosphere(radius=r, subdivisions=2), mass=0.1, name="obj"), hand)
    k = [s.name for s in hand.synergies].index(syn)
    poses = np.concatenate([at(centre), at((0, 0, 0))])  # the second cuts into the sphere: never simulated
    ev.assign(poses, [k, k])
    res = ev.evaluate(poses, dr_trials=0)
    assert res.success[0] and not res.valid[1]
    rec = ev.joint_record(poses)
    T = rec["rest_transforms"]
    np.testing.assert_allclose(T[0, :3, :3] @ T[0, :3, :3].T, np.eye(3), atol=1e-9)
    assert np.linalg.norm(T[0, :3, 3] - poses[0, :3, 3]) < 0.12 and np.isnan(T[1]).all()
    np.testing.assert_array_equal(rec["grasp_qpos"][0], res.q_grasp[0])
    rest_q = rec["grasp_qpos"][:1]
    assert not ev.penetrates(object_qpos(T[:1]), rest_q)[0] and ev.penetrates(object_qpos(poses[:1]), rest_q)[0]


def pinch_case(hand):
    """(centre, extents, synergy) of a box pinched between the thumb and index (two Barrett fingers)."""
    if hand.thumb:  # thumb against index: a box spanning the gap between their tips when closed
        tips = hand.fingertips(hand.targets("pinch"))
        a, b = tips["thumb"], tips["index"]
        centre, ext, syn = 0.5 * (a + b), np.maximum(np.abs(a - b) + 0.012, 0.02), "pinch"
    else:  # two Barrett fingers from opposite sides
        centre, ext, syn = (0, 0, 0.05), np.array([0.04, 0.05, 0.04]), "all"
    return centre, ext, syn


def test_box_pinched(hand):
    centre, ext, syn = pinch_case(hand)
    res = run(hand, trimesh.creation.box(extents=ext), centre, syn, mass=0.03)
    assert res.valid[0] and res.success[0], (res.touched, res.fitness)


def test_wider_than_the_span_is_never_a_success(hand):
    r = 0.6 * hand.span + 0.05  # a sphere wider than the widest opposing fingertips, resting on the palm face
    for syn in hand.synergies:
        res = run(hand, trimesh.creation.icosphere(radius=r, subdivisions=2), (0, 0, r + 0.002), syn.name)
        assert not res.success[0], syn.name


def test_out_of_reach_never_touches(hand):
    res = run(hand, trimesh.creation.icosphere(radius=0.03, subdivisions=1), (0, 0, hand.reach + 0.1), hand.synergies[0].name)
    assert res.valid[0] and not res.touched[0] and not res.success[0] and res.fitness[0] == 0


def test_penetrating_pose_is_invalid(hand):
    res = run(hand, trimesh.creation.icosphere(radius=0.03, subdivisions=1), (0, 0, 0), hand.synergies[0].name)
    assert not res.valid[0] and res.steps[0] == 0


def test_heavy_slippery_object_is_dropped(hand):
    # the pinched box again, 100 times heavier and nearly frictionless (a wrapped object is caged and
    # stays held whatever its friction: not this case). The Barrett's three fingers cage the pinch
    # case's box against the palm, so it holds a 3 cm cube at its fingertips instead, 7 cm out.
    if hand.thumb is None:
        centre, ext, syn = (0, 0, 0.07), np.full(3, 0.03), "all"
        light = run(hand, trimesh.creation.box(extents=ext), centre, syn, mass=0.03, friction=1.0)
        assert light.success[0] and light.fitness[0] == 2  # the same grasp holds a light, grippy cube
    else:
        centre, ext, syn = pinch_case(hand)
    res = run(hand, trimesh.creation.box(extents=ext), centre, syn, mass=3.0, friction=0.05)
    assert res.fitness[0] < 2


@pytest.mark.slow
def test_deterministic_whatever_the_batch(hand):
    centre, r, syn = POWER[hand.name]
    obj = prepare_object(trimesh.creation.icosphere(radius=r, subdivisions=2), mass=0.1, name="obj")
    rng = np.random.default_rng(0)
    poses = np.repeat(at(centre), 4, axis=0)
    poses[:, :3, 3] += rng.normal(0, 0.004, (4, 3))
    k = [s.name for s in hand.synergies].index(syn)
    a = HandEvaluator(obj, hand).evaluate(poses, k, seed=3, dr_trials=2)
    b = HandEvaluator(obj, hand, threads=2, chunk=1).evaluate(poses[::-1], k, seed=3, dr_trials=2)
    for f in ("valid", "touched", "success", "fitness", "dr_holds", "dr_trials", "q_grasp", "steps"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f)[::-1], err_msg=f)
    # re-trial j's noise does not depend on which first asks for it
    ev = HandEvaluator(obj, hand)
    h2, _ = ev.retrials(poses[:1], 3, 2, synergy=k)
    h1, _ = ev.retrials(poses[:1], 3, 1, first=1, synergy=k)
    assert h2[0, 1] == h1[0, 0]


def test_protocol_is_named_and_versioned():
    assert QDG_HAND_1.id == "qdg-hand@1"
    assert (QDG_HAND_1.shake_distance, QDG_HAND_1.shake_time, QDG_HAND_1.shake_checks) == (0.0208, 0.25, 4)


def test_hand_protocol_2_has_the_sequential_label():
    assert DEFAULT_HAND_PROTOCOL == QDG_HAND_2.id == "qdg-hand@2"
    assert QDG_HAND_1.label_rule(3).kind == "k-of-k"
    assert QDG_HAND_2.label_rule() == QDG_SHAKE_4.label_rule()
    # @2's trial is @1's: only the label settings (and the re-trial cap) differ
    same = {k for k in vars(QDG_HAND_1) if getattr(QDG_HAND_1, k) == getattr(QDG_HAND_2, k)}
    assert set(vars(QDG_HAND_1)) - same == {"version", "dr_trials", "robust_rule", "robust_prior", "robust_max_trials"}


def test_engine_contract_and_assigned_synergies(tmp_path):
    hand = load_hand(hand_yaml("allegro_right", tmp_path))
    centre, r, syn = POWER[hand.name]
    ev = HandEvaluator(prepare_object(trimesh.creation.icosphere(radius=r, subdivisions=2), mass=0.1, name="obj"), hand)
    assert isinstance(ev, TrialEngine) and ev.gripper is hand and ev.label_rule.kind == "bayes"
    k = [s.name for s in hand.synergies].index(syn)
    poses = np.concatenate([at(centre), at((0.3, 0, 0.04))])  # held; out of reach
    with pytest.raises(Exception, match="no synergy"):
        ev.evaluate(poses, dr_trials=0)
    ev.assign(poses, np.array([k, 0]))
    ev.assign(poses, np.array([0, 0]))  # the first assignment wins
    res = ev.evaluate(poses, dr_trials=0)  # the search's call: the synergy comes with the pose
    np.testing.assert_array_equal(res.synergy, [k, 0])
    assert res.success[0] and not res.touched[1]
    lab = res.labels()
    assert set(lab) >= {"valid", "robust", "hold_estimate", "hold_lower"} and lab["fitness"][0] == 2
    rec = ev.joint_record(poses)
    np.testing.assert_array_equal(rec["grasp_qpos"], res.q_grasp)
    np.testing.assert_array_equal(rec["squeeze_qpos"], res.q_squeeze)
    assert not ev.collides(poses).any()
