"""Physical behaviour of the qdg-shake trials on real cases (docs/protocols.md), for every version."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from qdgset.errors import ConfigError
from qdgset.grippers import panda
from qdgset.objects.prepare import prepare_object
from qdgset.sim.trial import Evaluator

DOWN = np.array([0.0, 0.0, -1.0])
X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])


def box(extents, mass=0.1, friction=1.0):
    return prepare_object(trimesh.creation.box(extents=extents), mass=mass, friction=friction, name="box")


PROTOCOLS = ["qdg-shake@1", "qdg-shake@2", "qdg-shake@3"]


@pytest.fixture(scope="module", params=PROTOCOLS)
def protocol(request):
    return request.param


@pytest.fixture(scope="module")
def cube_eval(protocol):
    return Evaluator(box([0.05, 0.05, 0.05]), protocol)


def test_graspable_box_face_holds(cube_eval):
    T = panda.grasp_pose([0, 0, 0], DOWN, X)
    r = cube_eval.evaluate(T[None], seed=0, dr_trials=5)
    assert r.valid[0] and r.touched[0] and r.success[0]
    assert r.fitness[0] == 2 and r.robust[0]
    assert r.quality[0] >= 0.8
    assert r.trials[0] == 1 + 5


def test_same_pose_turned_across_wide_side_does_not_grip(protocol):
    ev = Evaluator(box([0.05, 0.10, 0.05]), protocol)
    across_5cm = panda.grasp_pose([0, 0, 0], DOWN, X)
    across_10cm = panda.grasp_pose([0, 0, 0], DOWN, Y)  # rotated 90° about the approach axis
    r = ev.evaluate(np.stack([across_5cm, across_10cm]), seed=0, dr_trials=0)
    assert r.success[0] and r.fitness[0] == 2
    assert not r.success[1]
    assert not r.valid[1]  # the open fingers (8 cm) cannot straddle 10 cm: they cut into the box


def test_too_wide_face_fails(protocol):
    ev = Evaluator(box([0.09, 0.04, 0.04]), protocol)
    r = ev.evaluate(panda.grasp_pose([0, 0, 0], DOWN, X)[None], seed=0, dr_trials=0)
    assert not r.success[0]


def test_closing_on_air_fails(cube_eval):
    T = panda.grasp_pose([0, 0, 0.30], DOWN, X)
    r = cube_eval.evaluate(T[None], seed=0)
    assert r.valid[0] and not r.touched[0] and not r.success[0]
    assert r.fitness[0] == 0 and np.isnan(r.quality[0])
    assert r.steps[0] == 0  # the object is outside the fingers' swept volume: no simulation needed


def test_object_beside_the_fingers_is_not_simulated(cube_eval):
    # The cube is 6 cm off to the side (along y, across the finger width): closing cannot touch it.
    T = panda.grasp_pose([0, 0.06, 0], DOWN, X)
    r = cube_eval.evaluate(T[None], seed=0)
    assert r.valid[0] and not r.touched[0] and r.steps[0] == 0
    # Just touching the swept volume is simulated and judged by the physics.
    T2 = panda.grasp_pose([0, 0.03, 0], DOWN, X)
    r2 = cube_eval.evaluate(T2[None], seed=0, dr_trials=0)
    assert r2.valid[0] and r2.steps[0] > 0


def test_pose_through_object_is_invalid_and_not_simulated(cube_eval):
    T = panda.grasp_pose([0, 0, 0], DOWN, X, tcp_z=0.02)  # hand body inside the cube
    r = cube_eval.evaluate(T[None], seed=0)
    assert not r.valid[0] and r.steps[0] == 0 and r.trials[0] == 1
    assert cube_eval.collides(T[None])[0]


def test_low_friction_drops(protocol):
    slippery = Evaluator(box([0.05, 0.05, 0.05], mass=0.3, friction=0.02), protocol)
    r = slippery.evaluate(panda.grasp_pose([0, 0, 0], DOWN, X)[None], seed=0, dr_trials=0)
    assert r.success[0]  # it is touched by both fingers ...
    assert r.fitness[0] < 2 and not r.robust[0]  # ... but slips out while shaken


def test_grasp_held_by_fingertips_only_is_weaker_than_full_pad(cube_eval):
    # Only the last 2 mm of the pads touch the cube: the rotation shake must be harder to survive
    # than a full-pad grasp, and never easier.
    full = panda.grasp_pose([0, 0, 0], DOWN, X)
    tip = panda.grasp_pose([0, 0, 0.025 + 0.0075], DOWN, X)
    r = cube_eval.evaluate(np.stack([full, tip]), seed=0, dr_trials=4)
    assert r.quality[0] >= r.quality[1] or np.isnan(r.quality[1])


def test_bad_pose_arrays_are_refused(cube_eval):
    with pytest.raises(ConfigError):
        cube_eval.evaluate(np.zeros((3, 3)))
    bad = np.eye(4)[None].copy()
    bad[0, 0, 0] = 2.0
    with pytest.raises(ConfigError):
        cube_eval.evaluate(bad)
    nan = np.eye(4)[None].copy()
    nan[0, 0, 3] = np.nan
    with pytest.raises(ConfigError):
        cube_eval.evaluate(nan)
    assert len(cube_eval.evaluate(np.zeros((0, 4, 4)))) == 0


def test_bench_trial_refuses_zero_poses(capsys):
    from qdgset.cli import main

    assert main(["bench", "trial", "--objects", "box", "--poses", "0"]) == 2
    assert "--poses" in capsys.readouterr().err
