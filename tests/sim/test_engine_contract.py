"""Both engines implement the engine contract (qdgset.sim.engine.TrialEngine) under the same names,
and the search uses nothing else; MuJoCo's unstable-rollout warnings are counted, not printed."""

from __future__ import annotations

import ast
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

from qdgset.objects.prepare import prepare_object
from qdgset.sim.engine import TrialEngine, mujoco_warning_count, route_mujoco_warnings
from qdgset.sim.trial import Evaluator

SRC = Path(__file__).resolve().parents[2] / "src" / "qdgset"
CONTRACT = {"obj", "protocol", "gripper", "robust_k", "label_rule", "unstable_rollouts", "evaluate", "retrials", "collides",
            "weights"}


@pytest.fixture(scope="module")
def box():
    return prepare_object(trimesh.creation.box(extents=[0.05, 0.07, 0.12]), mass=0.2, name="box")


def test_both_engines_satisfy_the_contract(box):
    ev = Evaluator(box, "qdg-shake-fast")
    assert isinstance(ev, TrialEngine)
    pytest.importorskip("pybullet")
    from qdgset.sim.pybullet_engine import PyBulletEvaluator

    with PyBulletEvaluator(box, "qdg-shake-fast") as pb:
        assert isinstance(pb, TrialEngine)
        poses = np.repeat(np.eye(4)[None], 2, axis=0)
        poses[:, 2, 3] = [-0.3, 0.0]  # far below the box: free; at its centre: through it
        assert pb.collides(poses).tolist() == ev.collides(poses).tolist() == [False, True]
        assert np.allclose(pb.weights(poses), ev.weights(poses))


def test_the_search_calls_only_the_contract():
    """Every attribute the search layer reads on an evaluator is a name of the contract."""
    used = set()
    for path in (SRC / "search").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and isinstance(node.value, (ast.Name, ast.Attribute)):
                base = node.value.attr if isinstance(node.value, ast.Attribute) else node.value.id
                if base in ("evaluator", "ev"):
                    used.add(node.attr)
    assert used and used <= CONTRACT, used - CONTRACT


def test_unstable_rollouts_are_counted_not_printed(capfd):
    route_mujoco_warnings()
    m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><freejoint/><geom size=".1"/></body></worldbody></mujoco>')
    d = mujoco.MjData(m)
    before = mujoco_warning_count()
    d.qvel[:] = 1e300  # diverges at once: MuJoCo warns and resets the data
    mujoco.mj_step(m, d)
    assert mujoco_warning_count() == before + 1
    out, err = capfd.readouterr()
    assert "unstable" not in out + err
