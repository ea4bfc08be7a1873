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
