"""Outcomes are bit-identical across batch sizes, thread counts and order (docs/conventions.md, docs/protocols.md)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from qdgset.grippers import panda
from qdgset.objects.prepare import prepare_object
from qdgset.sim.trial import Evaluator, TrialResults

FIELDS = ["valid", "touched", "success", "fitness", "robust", "quality", "dr_holds", "steps", "trials"]


def surface_poses(mesh: trimesh.Trimesh, n: int, seed: int) -> np.ndarray:
    """Poses approaching random surface points along their inward normal, with noise."""
    rng = np.random.default_rng(seed)
    pts, fid = trimesh.sample.sample_surface(mesh, n, seed=seed)
    normals = mesh.face_normals[fid]
    out = []
    for p, nrm in zip(pts, normals):
        tilt = Rotation.from_rotvec(rng.normal(0, 0.3, 3)).as_matrix()
        approach = tilt @ -nrm
        closing = np.cross(approach, rng.normal(size=3))
        depth = rng.uniform(0.0, 0.03)
        out.append(panda.grasp_pose(p - nrm * depth, approach, closing))
    return np.array(out)


def assert_same(a: TrialResults, b: TrialResults) -> None:
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


@pytest.fixture(scope="module")
def setup():
    mesh = trimesh.creation.box(extents=[0.05, 0.06, 0.07])
    obj = prepare_object(mesh, mass=0.15)
    poses = surface_poses(mesh, 500, seed=3)
    ev = Evaluator(obj)
    ref = ev.evaluate(poses, seed=11, dr_trials=2)
    assert ref.success.sum() >= 20 and (~ref.valid).sum() >= 20 and (ref.valid & ~ref.success).sum() >= 20
    return obj, poses, ref


def batched(ev: Evaluator, poses: np.ndarray, size: int) -> TrialResults:
    return TrialResults.concatenate([ev.evaluate(poses[i : i + size], seed=11, dr_trials=2) for i in range(0, len(poses), size)])


@pytest.mark.slow
def test_batch_size_one_seven_and_all(setup):
    obj, poses, ref = setup
    ev = Evaluator(obj)
    sub = poses[:120]
    ref_sub = ev.evaluate(sub, seed=11, dr_trials=2)
    assert_same(batched(ev, sub, 1), ref_sub)
    assert_same(batched(ev, poses, 7), ref)
    for f in FIELDS:  # the first 120 of the full batch equal the 120 evaluated alone
        np.testing.assert_array_equal(getattr(ref, f)[:120], getattr(ref_sub, f), err_msg=f)


def test_two_threads_and_small_chunks(setup):
    obj, poses, ref = setup
    assert_same(Evaluator(obj, threads=2, chunk=37).evaluate(poses, seed=11, dr_trials=2), ref)


def test_reversed_order(setup):
    obj, poses, ref = setup
    rev = Evaluator(obj).evaluate(poses[::-1], seed=11, dr_trials=2)
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(rev, f)[::-1], getattr(ref, f), err_msg=f)


def test_same_evaluator_reused_gives_same_answers(setup):
    obj, poses, ref = setup
    ev = Evaluator(obj)
    ev.evaluate(poses[200:260], seed=5, dr_trials=3)  # unrelated work first: nothing may leak
    assert_same(ev.evaluate(poses, seed=11, dr_trials=2), ref)


def test_seed_changes_only_randomised_labels(setup):
    obj, poses, ref = setup
    other = Evaluator(obj).evaluate(poses, seed=12, dr_trials=2)
    for f in ["valid", "touched", "success", "fitness"]:
        np.testing.assert_array_equal(getattr(other, f), getattr(ref, f))


@pytest.fixture(scope="module")
def concave():
    """A U-shaped block (concave, so CoACD decomposes it into several convex parts), default protocol."""
    parts = [
        trimesh.creation.box(bounds=[[-0.04, -0.02, 0.0], [0.04, 0.02, 0.015]]),
        trimesh.creation.box(bounds=[[-0.04, -0.02, 0.0], [-0.025, 0.02, 0.06]]),
        trimesh.creation.box(bounds=[[0.025, -0.02, 0.0], [0.04, 0.02, 0.06]]),
    ]
    mesh = trimesh.boolean.union(parts)
    obj = prepare_object(mesh, mass=0.12, decomposition="coacd")
    assert len(obj.parts) >= 3
    poses = surface_poses(mesh, 160, seed=4)
    return obj, poses


@pytest.mark.slow
def test_multi_part_object_is_order_batch_and_thread_independent(concave):
    obj, poses = concave
    ev = Evaluator(obj, "qdg-shake@3")  # k of k: 2 re-trials decide its robust label
    ref = ev.evaluate(poses, seed=2, dr_trials=2)
    assert ref.success.sum() >= 5 and ref.robust.sum() >= 1
    assert_same(TrialResults.concatenate([ev.evaluate(poses[i : i + 7], seed=2, dr_trials=2) for i in range(0, len(poses), 7)]), ref)
    rev = ev.evaluate(poses[::-1], seed=2, dr_trials=2)
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(rev, f)[::-1], getattr(ref, f), err_msg=f)
    assert_same(Evaluator(obj, "qdg-shake@3", threads=2, chunk=16).evaluate(poses, seed=2, dr_trials=2), ref)


def test_robust_label_reads_only_the_first_k_retrials(setup):
    """The robust label is the first ``robust_k`` re-trials of a success: running 3 or the protocol's
    10 gives the same labels (re-trial noise is drawn per seed, pose and re-trial), which is why
    ``qdgset bench learn`` re-labels ACRONYM's grasps with 3 (qdgset.bench.learn.RELABEL_DR)."""
    obj, poses, _ = setup
    sub = poses[:120]
    three = Evaluator(obj, "qdg-shake@3", robust_k=3).evaluate(sub, seed=11, dr_trials=3)  # k of k
    ten = Evaluator(obj, "qdg-shake@3", robust_k=3).evaluate(sub, seed=11, dr_trials=10)
    assert three.robust.sum() >= 5
    for f in ("valid", "touched", "success", "fitness", "robust"):
        np.testing.assert_array_equal(getattr(three, f), getattr(ten, f), err_msg=f)
    assert (ten.trials >= three.trials).all()  # the other 7 re-trials ran, and changed no label


def test_retrials_build_model_copies_a_slice_at_a_time(setup, monkeypatch):
    """Each randomised re-trial runs on its own model copy; ``retrials`` of many poses built them all
    at once (``qdgset evaluate --dr 20`` on ~440 poses of the YCB mug took 24 GB and was killed).
    It now slices the poses so that one call holds at most ``chunk`` copies; outcomes are unchanged."""
    obj, poses, _ = setup
    sub = poses[:12]
    ref = Evaluator(obj, "qdg-shake@3").retrials(sub, 5, 4)
    ev = Evaluator(obj, "qdg-shake@3", chunk=8)
    sizes = []
    run = ev._run_stages

    def counting(states, models=None, weights=None):
        sizes.append(0 if models is None else len(models))
        return run(states, models, weights)

    monkeypatch.setattr(ev, "_run_stages", counting)
    got = ev.retrials(sub, 5, 4)
    np.testing.assert_array_equal(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])
    assert sizes and max(sizes) <= 8
