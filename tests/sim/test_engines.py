"""``qdgset.sim.engines``: one factory gives the engine of a parallel-jaw gripper or a hand, and the
commands that build engines through it take a hand YAML (docs/grippers.md, "Using a gripper")."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import trimesh

from qdgset.cli import main
from qdgset.errors import ConfigError
from qdgset.objects.prepare import prepare_object
from qdgset.sim.engine import TrialEngine
from qdgset.sim.engines import engine_protocol_id, make_engine
from qdgset.sim.hand_trial import HandEvaluator
from qdgset.sim.trial import Evaluator

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hands_helpers import toy_hand  # noqa: E402


@pytest.fixture(scope="module")
def ball():
    return prepare_object(trimesh.creation.icosphere(radius=0.02, subdivisions=2), mass=0.05, name="ball")


def test_one_factory_for_both_kinds(tmp_path, ball):
    hand = toy_hand(tmp_path)
    e = make_engine(ball, str(hand))
    assert isinstance(e, HandEvaluator) and isinstance(e, TrialEngine) and e.protocol.id == "qdg-hand@2"
    g = make_engine(ball, "wsg50", "qdg-shake@3")
    assert isinstance(g, Evaluator) and isinstance(g, TrialEngine) and g.protocol.id == "qdg-shake@3"
    assert engine_protocol_id("qdg-shake", str(hand)) == "qdg-hand@2"
    assert engine_protocol_id("qdg-hand@1", str(hand)) == "qdg-hand@1"
    assert engine_protocol_id(None, "panda") == "qdg-shake@4"
    with pytest.raises(ConfigError, match="is a hand protocol"):
        make_engine(ball, "panda", "qdg-hand@2")


def test_bench_trial_takes_a_hand(tmp_path, capsys):
    out = tmp_path / "t.json"
    assert main(["bench", "trial", "--objects", "box", "--poses", "40", "--gripper", str(toy_hand(tmp_path)),
                 "--dr", "0", "--json", str(out)]) == 0
    f = json.loads(out.read_text())["box"]
    assert f["protocol"] == "qdg-hand@2" and f["gripper"] == "toy" and "pybullet" not in f and "baseline" not in f
    assert "is a hand: no baseline protocol or PyBullet run" in capsys.readouterr().out


def test_bench_search_takes_a_hand(tmp_path):
    hand = toy_hand(tmp_path)
    out = tmp_path / "bs"
    assert main(["bench", "search", "--objects", "box", "--methods", "approach-robust,polar", "--budget", "60",
                 "--seeds", "0,", "--gripper", str(hand), "--judge", "none", "--out", str(out)]) == 0
    rows = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    assert {r["method"] for r in rows} == {"approach-robust", "polar"} and {r["protocol"] for r in rows} == {"qdg-hand@2"}
    # the PyBullet judge takes parallel-jaw grippers only: refused in one line
    assert main(["bench", "search", "--objects", "box", "--methods", "polar", "--budget", "60", "--seeds", "0,",
                 "--gripper", str(hand), "--out", str(tmp_path / "bs2")]) == 2
