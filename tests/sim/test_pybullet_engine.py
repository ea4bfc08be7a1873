"""The default trial protocol on PyBullet: physical cases, clean state between trials, agreement with MuJoCo."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from qdgset.errors import ConfigError
from qdgset.grippers import panda
from qdgset.objects.prepare import PreparedObject, prepare_object
from qdgset.sim.pybullet_engine import PyBulletEvaluator, agreement, erode_hull
from qdgset.sim.protocol import DEFAULT_PROTOCOL
from qdgset.sim.trial import Evaluator, TrialResults

pytest.importorskip("pybullet")

DOWN = np.array([0.0, 0.0, -1.0])
X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])
PAD = panda.MAX_FINGER + float(panda.hand_geometry().finger_left[:, 0].min())  # open left pad, x in G
LABELS = ("valid", "touched", "success", "fitness", "robust", "quality", "dr_holds", "dr_trials", "steps", "trials")


def box(extents, mass=0.1, friction=1.0):
    return prepare_object(trimesh.creation.box(extents=extents), mass=mass, friction=friction, name="box")


def centre_grasp(offset=(0.0, 0.0, 0.0), closing=X):
    """TCP at the box centre (+ offset), approach -z of the object, fingers along ``closing``."""
    return panda.grasp_pose(np.asarray(offset, dtype=float), DOWN, closing)


def assert_same(a: TrialResults, b: TrialResults) -> None:
    for name in LABELS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.fixture(scope="module")
def cube():
    return box([0.05, 0.05, 0.05])


@pytest.fixture(scope="module")
def cube_pb(cube):
    # k of k (@3): these tests count a trial's steps with 2 re-trials; the sequential label is the
    # same code above the engines (qdgset.sim.results.combine_results, tests/sim/test_label.py)
    ev = PyBulletEvaluator(cube, "qdg-shake@3")
    yield ev
    ev.close()


def test_pose_convention_matches_the_brief():
    T = centre_grasp()
    np.testing.assert_allclose(T[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, panda.TCP_Z], atol=1e-12)


def test_eroded_hull_plus_margin_is_the_original():
    v = trimesh.creation.box(extents=[0.05, 0.03, 0.02]).vertices
    e = erode_hull(v, 0.001)
    np.testing.assert_allclose(e.max(0) - e.min(0), [0.048, 0.028, 0.018], atol=1e-9)
    assert erode_hull(trimesh.creation.box(extents=[0.05, 0.05, 0.0015]).vertices, 0.001) is None


def test_distances_are_true_despite_bullet_margin(cube_pb):
    """An open finger pad 0.5 mm / 1.5 mm inside the cube face: valid / invalid as in MuJoCo (tol 0.5 mm)."""
    # The open left pad sits at x = PAD (just under 0.04), the cube face at x = 0.025.
    inside_04 = centre_grasp(offset=(0.025 - 0.0004 - PAD, 0.0, 0.0))
    inside_15 = centre_grasp(offset=(0.025 - 0.0015 - PAD, 0.0, 0.0))
    hit = cube_pb.collides(np.stack([inside_04, inside_15]))
    mj = Evaluator(cube_pb.obj).collides(np.stack([inside_04, inside_15]))
    assert list(hit) == [False, True]
    assert list(hit) == list(mj)


def test_box_gripped_at_its_centre_holds(cube_pb):
    r = cube_pb.evaluate(centre_grasp()[None], seed=0, dr_trials=2)
    assert r.valid[0] and r.touched[0] and r.success[0]
    assert r.fitness[0] == 2 and r.robust[0]
    assert r.dr_trials[0] == 2 and r.trials[0] == 3
    assert r.quality[0] == 1.0
    p = cube_pb.protocol
    # Protocol timesteps, not substeps: @2 closes until the fingers rest, so a held trial costs at
    # most the full closing time plus the hold and both shakes.
    assert 3 * (p.settle_time / p.timestep + p.hold_steps + 2 * p.shake_steps) < r.steps[0] <= 3 * p.full_steps


def test_same_pose_turned_across_the_wide_side_does_not_grip():
    ev = PyBulletEvaluator(box([0.05, 0.10, 0.05]))
    r = ev.evaluate(np.stack([centre_grasp(), centre_grasp(closing=Y)]), seed=0, dr_trials=0)
    assert r.success[0] and r.fitness[0] == 2
    assert not r.success[1]
    assert not r.valid[1]  # 8 cm open fingers cannot straddle 10 cm


def test_closing_on_air_fails(cube_pb):
    r = cube_pb.evaluate(centre_grasp(offset=(0.0, 0.0, 0.3))[None], seed=0)
    assert r.valid[0] and not r.touched[0] and not r.success[0]
    assert r.fitness[0] == 0 and np.isnan(r.quality[0])
    assert r.steps[0] <= cube_pb.protocol.close_steps and r.trials[0] == 1


def test_pose_through_the_object_is_invalid(cube_pb):
    T = panda.grasp_pose([0, 0, 0], DOWN, X, tcp_z=0.02)  # hand body inside the cube
    r = cube_pb.evaluate(T[None], seed=0)
    assert not r.valid[0] and r.steps[0] == 0 and r.trials[0] == 1
    assert list(cube_pb.collides(np.stack([T, centre_grasp()]))) == [True, False]


def test_low_friction_drops_in_the_shakes():
    ev = PyBulletEvaluator(box([0.05, 0.05, 0.05], mass=0.5, friction=0.05))
    r = ev.evaluate(centre_grasp()[None], seed=0, dr_trials=0)
    assert r.success[0]  # both fingers touch it ...
    assert r.fitness[0] < 2 and not r.robust[0]  # ... but it slips out while shaken


def _batch():
    return np.stack(
        [
            centre_grasp(),
            centre_grasp(offset=(0.004, 0.01, 0.012), closing=np.array([1.0, 0.15, 0.0])),  # edge-ish, tilted
            centre_grasp(offset=(0.0, 0.0, 0.3)),  # air
            panda.grasp_pose([0, 0, 0], DOWN, X, tcp_z=0.02),  # through
            centre_grasp(offset=(0.0, 0.0, 0.02)),  # fingertips only
        ]
    )


def test_results_do_not_depend_on_order_or_batch(cube_pb):
    P = _batch()
    fwd = cube_pb.evaluate(P, seed=3, dr_trials=2)
    rev = cube_pb.evaluate(P[::-1], seed=3, dr_trials=2)
    one = TrialResults.concatenate([cube_pb.evaluate(P[i : i + 1], seed=3, dr_trials=2) for i in range(len(P))])
    for name in LABELS:
        np.testing.assert_array_equal(getattr(fwd, name), getattr(rev, name)[::-1], err_msg=name)
    assert_same(fwd, one)


def test_randomised_trials_leave_nothing_behind(cube):
    """Friction and mass of a DR re-trial never reach the next trial, in any evaluator history."""
    P = _batch()[:2]
    fresh = PyBulletEvaluator(cube).evaluate(P, seed=0, dr_trials=0)
    ev = PyBulletEvaluator(cube)
    ev.evaluate(P, seed=1, dr_trials=3)
    ev.evaluate(P[::-1], seed=2, dr_trials=1)
    assert_same(ev.evaluate(P, seed=0, dr_trials=0), fresh)


def test_more_than_16_convex_parts(cube):
    """A 5 cm cube made of 20 columns (4 x 5 in x-y): gripped like the single hull, every part collides."""
    parts = []
    for i in range(4):
        for j in range(5):
            lo = np.array([-0.025 + 0.0125 * i, -0.025 + 0.01 * j, -0.025])
            parts.append(trimesh.creation.box(bounds=[lo, lo + [0.0125, 0.01, 0.05]]).vertices.copy())
    obj = PreparedObject(
        name="columns", mesh=cube.mesh, parts=parts, mass=cube.mass, com=cube.com, inertia=cube.inertia, friction=1.0
    )
    ev = PyBulletEvaluator(obj)
    r = ev.evaluate(centre_grasp()[None], seed=0, dr_trials=0)
    assert r.success[0] and r.fitness[0] == 2
    # The open left pad cuts 2 mm into the last column only (part 19: x, y maxima; the finger spans
    # y ±0.0105 about its centre, here y = 0.0155 .. 0.0365).
    T = centre_grasp(offset=(0.025 - 0.002 - PAD, 0.026, 0.0))
    assert ev.collides(T[None])[0]
    cut = [p for k, p in enumerate(parts) if k != 19]
    other = PreparedObject(name="cut", mesh=cube.mesh, parts=cut, mass=cube.mass, com=cube.com, inertia=cube.inertia)
    assert not PyBulletEvaluator(other).collides(T[None])[0]


def test_agrees_with_mujoco_on_the_clear_cases():
    cube = box([0.05, 0.05, 0.05])
    wide = box([0.05, 0.10, 0.05])
    slippery = box([0.05, 0.05, 0.05], mass=0.5, friction=0.05)
    cases = [
        (cube, np.stack([centre_grasp(), centre_grasp(offset=(0, 0, 0.3)), panda.grasp_pose([0, 0, 0], DOWN, X, tcp_z=0.02)])),
        (wide, np.stack([centre_grasp(), centre_grasp(closing=Y)])),
        (slippery, centre_grasp()[None]),
    ]
    for obj, P in cases:
        mj = Evaluator(obj).evaluate(P, seed=0, dr_trials=0)
        pb = PyBulletEvaluator(obj).evaluate(P, seed=0, dr_trials=0)
        a = agreement(mj, pb)
        assert a["valid"] == a["touched"] == a["success"] == a["fitness"] == a["robust"] == 1.0, (obj.name, a)


def test_agreement_counts():
    def res(valid, success, fitness, robust):
        n = len(valid)
        return TrialResults(
            valid=np.array(valid, bool), touched=np.array(success, bool), success=np.array(success, bool),
            fitness=np.array(fitness, np.int8), robust=np.array(robust, bool), quality=np.full(n, np.nan),
            dr_holds=np.zeros(n, np.int16), dr_trials=np.zeros(n, np.int16), steps=np.zeros(n, np.int64),
            trials=np.ones(n, np.int64),
        )

    a = res([1, 1, 1, 0], [1, 1, 0, 0], [2, 1, 0, 0], [1, 0, 0, 0])
    b = res([1, 1, 0, 0], [1, 0, 0, 0], [2, 0, 0, 0], [0, 0, 0, 0])
    out = agreement(a, b)
    assert out["n"] == 4
    assert out["valid"] == 0.75 and out["success"] == 0.75 and out["fitness"] == 0.75 and out["robust"] == 0.75
    assert out["valid_confusion"] == {"mj0_pb0": 1, "mj0_pb1": 0, "mj1_pb0": 1, "mj1_pb1": 2}
    assert out["success_confusion"] == {"mj0_pb0": 2, "mj0_pb1": 0, "mj1_pb0": 1, "mj1_pb1": 1}
    assert out["robust_confusion"]["mj1_pb0"] == 1
    assert agreement(a, a)["success_kappa"] == 1.0
    with pytest.raises(ConfigError):
        agreement(a, res([1], [1], [2], [1]))


def test_interface_checks(cube_pb):
    with pytest.raises(ConfigError):
        cube_pb.evaluate(np.zeros((3, 3)))
    with pytest.raises(ConfigError):
        cube_pb.evaluate(centre_grasp()[None], dr_trials=-1)
    with pytest.raises(ConfigError):
        PyBulletEvaluator(cube_pb.obj, substeps=0)
    assert len(cube_pb.evaluate(np.zeros((0, 4, 4)))) == 0
    s = cube_pb.settings
    assert s["engine"] == "pybullet" and s["protocol"] == "qdg-shake@3" and s["substeps"] >= 1  # the fixture's


def test_dynamics_reach_every_link():
    """Friction, mass and inertia land on every link (nominal and randomised), and nothing sticks."""
    parts = [trimesh.creation.box(bounds=[[-0.025 + 0.0025 * k, -0.025, -0.025], [-0.0225 + 0.0025 * k, 0.025, 0.025]]).vertices for k in range(20)]
    cube = box([0.05, 0.05, 0.05], mass=0.2, friction=0.8)
    obj = PreparedObject(name="slabs", mesh=cube.mesh, parts=parts, mass=cube.mass, com=cube.com, inertia=cube.inertia, friction=0.8)
    ev = PyBulletEvaluator(obj)
    p = ev.protocol
    I = np.sort(np.linalg.eigvalsh(cube.inertia))
    for ff, mf in ((1.0, 1.0), (0.5, 1.3), (1.0, 1.0)):
        d = ev.dynamics(friction_factor=ff, mass_factor=mf)
        objs = {k: v for k, v in d.items() if k.startswith("object/")}
        assert len(objs) == 20
        for v in objs.values():
            assert v["lateral_friction"] == pytest.approx(0.8 * ff)
            assert v["spinning_friction"] == pytest.approx(p.torsional_friction)
            assert v["rolling_friction"] == pytest.approx(p.rolling_friction)
        assert d["object/-1"]["mass"] == pytest.approx(0.2 * mf)
        assert sum(v["mass"] for v in objs.values()) == pytest.approx(0.2 * mf, rel=1e-6)
        np.testing.assert_allclose(np.sort(d["object/-1"]["inertia"]), I * mf, rtol=1e-9)
        for link in (1, 2, 3):
            assert d[f"hand/{link}"]["lateral_friction"] == 1.0 and d[f"hand/{link}"]["spinning_friction"] == 0.0
        assert d["hand/1"]["mass"] == pytest.approx(panda.HAND_MASS)
        assert d["hand/2"]["mass"] == d["hand/3"]["mass"] == pytest.approx(panda.FINGER_MASS + p.finger_armature)
