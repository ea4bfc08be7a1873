"""The physical cases hold for every built-in gripper, a user's own, and both Robotiq grippers read
from their ROS package (docs/grippers.md): a face pair narrower than the opening holds with
fitness 2, the same pose across a side wider than the opening is refused, closing on air fails
without simulation, a pose through the object is invalid, low friction drops, an object just
beyond the fingertips' reach is never touched; on MuJoCo and on PyBullet. Sizes are fractions of
each gripper's own opening and finger depth."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from qdgset.grippers.load import load_gripper
from qdgset.objects.prepare import prepare_object
from qdgset.sim.trial import Evaluator

DOWN = np.array([0.0, 0.0, -1.0])
X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])


def box(extents, mass=0.1, friction=1.0):
    return prepare_object(trimesh.creation.box(extents=extents), mass=mass, friction=friction, name="box")


@pytest.fixture(scope="module", params=["panda", "wsg50", "xarm", "toy", "robotiq_2f_85", "robotiq_2f_140"])
def gripper(request, tmp_path_factory, make_toy_gripper, robotiq_spec):
    if request.param == "toy":  # a user's URDF + YAML
        return load_gripper(make_toy_gripper(tmp_path_factory.mktemp("toy")))
    if request.param.startswith("robotiq"):  # examples/grippers: xacro from the ROS package
        return load_gripper(robotiq_spec(request.param))
    return load_gripper(request.param)


def _cube(g):
    """A cube a bit over half the opening, no taller than the fingers are deep."""
    side = min(0.55 * g.max_opening, 0.9 * g.finger_depth)
    return side


def _slippery(g):
    """Friction of the heavy slippery box: 0.02, less for a hand squeezing harder than 80 N, so the
    friction the pads can give (2 × force × friction ≤ 3.2 N) stays near the 0.3 kg box's weight."""
    return 0.02 * min(1.0, 80.0 / g.grasp_force)


def _reach(g):
    """The farthest the fingertips reach along the approach axis over the whole stroke (m, G): a
    linkage's pads move along z on their arc (the heights are at half opening)."""
    if not g.linkage:
        return g.fingertip_z
    half = g.finger_offset(0.5 * g.max_finger)[2]
    return g.fingertip_z + max(g.finger_offset(q)[2] - half for q in np.linspace(0.0, g.max_finger, 65))


def _beyond_the_fingertips(g, s):
    """A pose whose fingertips stop 3 mm short of the top face of a cube of side ``s``."""
    return g.grasp_pose([0, 0, s / 2 + 0.003 + (_reach(g) - g.tcp_z)], DOWN, X)


def test_narrow_face_pair_holds_with_fitness_2(gripper):
    s = _cube(gripper)
    ev = Evaluator(box([s, s, s]), gripper=gripper)
    r = ev.evaluate(gripper.grasp_pose([0, 0, 0], DOWN, X)[None], seed=0)  # the protocol's re-trials
    assert r.valid[0] and r.success[0] and r.fitness[0] == 2 and r.robust[0]
    # robust by the sequential label: it held the 11 re-trials in a row the label needs (docs/protocols.md)
    assert r.dr_holds[0] >= ev.label_rule.min_trials and r.hold_lower[0] > 0.8


def test_same_pose_across_a_side_wider_than_the_opening_is_refused(gripper):
    s = _cube(gripper)
    ev = Evaluator(box([s, 1.25 * gripper.max_opening, s]), gripper=gripper)
    r = ev.evaluate(np.stack([gripper.grasp_pose([0, 0, 0], DOWN, X), gripper.grasp_pose([0, 0, 0], DOWN, Y)]),
                    seed=0, dr_trials=0)
    assert r.success[0] and r.fitness[0] == 2
    assert not r.valid[1] and not r.success[1]


def test_closing_on_air_fails_without_simulation(gripper):
    s = _cube(gripper)
    ev = Evaluator(box([s, s, s]), gripper=gripper)
    r = ev.evaluate(gripper.grasp_pose([0, 0, 0.5], DOWN, X)[None], seed=0)
    assert r.valid[0] and not r.touched[0] and not r.success[0] and r.steps[0] == 0


def test_pose_through_the_object_is_invalid(gripper):
    s = _cube(gripper)
    ev = Evaluator(box([s, s, s]), gripper=gripper)
    T = gripper.grasp_pose([0, 0, 0], DOWN, X)
    T[:3, 3] += DOWN * (gripper.tcp_z - gripper.palm_z)  # the palm at the cube's centre
    r = ev.evaluate(T[None], seed=0)
    assert not r.valid[0] and r.steps[0] == 0


def test_low_friction_drops(gripper):
    s = _cube(gripper)
    # Friction 2 × force × 0.02 (at most 3.2 N) is below the weight of 0.3 kg under the shakes.
    ev = Evaluator(box([s, s, s], mass=0.3, friction=_slippery(gripper)), gripper=gripper)
    r = ev.evaluate(gripper.grasp_pose([0, 0, 0], DOWN, X)[None], seed=0, dr_trials=0)
    assert r.success[0] and r.fitness[0] < 2 and not r.robust[0]


def test_nothing_beyond_the_fingertips_is_touched(gripper):
    s = _cube(gripper)
    ev = Evaluator(box([s, s, s]), gripper=gripper)
    r = ev.evaluate(_beyond_the_fingertips(gripper, s)[None], seed=0, dr_trials=0)
    assert r.valid[0] and not r.touched[0] and not r.success[0]


@pytest.mark.slow
def test_pybullet_engine_agrees_on_the_cases(gripper):
    pytest.importorskip("pybullet")
    from qdgset.sim.pybullet_engine import PyBulletEvaluator

    s = _cube(gripper)
    poses = np.stack([gripper.grasp_pose([0, 0, 0], DOWN, X), gripper.grasp_pose([0, 0, 0.5], DOWN, X),
                      _beyond_the_fingertips(gripper, s)])
    with PyBulletEvaluator(box([s, s, s]), gripper=gripper) as pb:
        r = pb.evaluate(poses, seed=0, dr_trials=0)
    assert r.fitness[0] == 2 and not r.touched[1] and not r.touched[2] and not r.success[2]
    wide = np.stack([gripper.grasp_pose([0, 0, 0], DOWN, X), gripper.grasp_pose([0, 0, 0], DOWN, Y)])
    with PyBulletEvaluator(box([s, 1.25 * gripper.max_opening, s]), gripper=gripper) as pb:
        r = pb.evaluate(wide, seed=0, dr_trials=0)
    assert r.fitness[0] == 2 and not r.success[1]
    with PyBulletEvaluator(box([s, s, s], mass=0.3, friction=_slippery(gripper)), gripper=gripper) as pb:
        r = pb.evaluate(poses[:1], seed=0, dr_trials=0)
    assert r.success[0] and r.fitness[0] < 2
