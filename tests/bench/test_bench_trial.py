"""``qdgset bench trial``: its agreement runs pay the protocol's re-trials, and say so."""

from __future__ import annotations

import json

from qdgset.cli import main


def test_agreement_runs_carry_held_and_robust_labels(tmp_path, capsys):
    out = tmp_path / "trial.json"
    assert main(["bench", "trial", "--objects", "box", "--poses", "150", "--pybullet", "8", "--baseline", "",
                 "--dr", "1", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "1 re-trials per success" in printed and "held κ / robust κ" in printed
    f = json.loads(out.read_text())["box"]
    assert f["dr"] == 1
    for agreement in (f["agreement_half_dt"], f["pybullet"]["agreement"]):
        assert {"valid", "success", "held", "robust"} <= set(agreement)
        # robust needs held: a reference robust grasp is a held one
        assert agreement["robust"]["tp"] + agreement["robust"]["fn"] <= agreement["held"]["tp"] + agreement["held"]["fn"]


def test_negative_retrials_are_refused(capsys):
    assert main(["bench", "trial", "--objects", "box", "--poses", "10", "--dr", "-1"]) == 2
    assert "--dr" in capsys.readouterr().err


def test_progress_counts_the_objects_done(capsys):
    """The progress line advanced only at the very end (0/4 objects for a whole run)."""
    assert main(["bench", "trial", "--objects", "box,box", "--poses", "60", "--pybullet", "0",
                 "--baseline", "", "--dr", "0"]) == 0
    captured = capsys.readouterr()
    assert "box: done 1/2 objects" in captured.out + captured.err


def test_baseline_is_compared_on_the_robust_label_too(tmp_path, capsys):
    """@3 against @2 on the dataset's label: with re-trials, the baseline comparison carries the
    robust (k re-trials) agreement besides the nominal one; a protocol against itself agrees fully."""
    out = tmp_path / "trial.json"
    assert main(["bench", "trial", "--objects", "box", "--poses", "120", "--pybullet", "0", "--protocol", "qdg-shake@3",
                 "--baseline", "qdg-shake@3", "--dr", "1", "--json", str(out)]) == 0
    assert "robust κ between them (1 re-trials" in capsys.readouterr().out
    b = json.loads(out.read_text())["box"]["baseline"]
    assert b["agreement"]["held"]["fp"] == b["agreement"]["held"]["fn"] == 0
    r = b["agreement_dr"]["robust"]
    assert r["fp"] == r["fn"] == 0 and r["tp"] > 0
    assert main(["bench", "trial", "--objects", "box", "--poses", "60", "--pybullet", "0", "--dr", "0",
                 "--json", str(out)]) == 0
    assert json.loads(out.read_text())["box"]["baseline"]["agreement_dr"] is None
