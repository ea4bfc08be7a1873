"""``qdgset bench transfer`` end to end on a built-in box with tiny budgets: figures produced and consistent."""

from __future__ import annotations

import json

import pytest

from qdgset.bench.transfer import MAPPINGS, PIPELINE_MAPPING
from qdgset.cli import main


def test_transfer_bench_figures_are_consistent(tmp_path, capsys):
    out = tmp_path / "transfer.json"
    rc = main(["bench", "transfer", "--objects", "cube_5cm", "--core-budget", "300", "--augmentations", "1",
               "--threshold", "20", "--seed", "1", "--quiet", "--json", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "qdgset bench transfer" in text and "cube_5cm" in text and f"{PIPELINE_MAPPING} *" in text

    fig = json.loads(out.read_text())
    assert fig["settings"]["pipeline_mapping"] == PIPELINE_MAPPING
    assert fig["best_mapping"] in (*MAPPINGS, None)
    assert set(fig["pooled"]) == set(MAPPINGS)
    assert all(0.0 <= p["carried_over_fraction"] <= 1.0 for p in fig["pooled"].values())
    (obj,) = fig["objects"]
    k = fig["settings"]["robust_k"]
    core = obj["core"]
    assert core["trials"] >= 300 and core["successful"] >= 1, "the core search must find something to transfer"
    assert obj["transferred"] == core["successful"]
    (aug,) = obj["augmentations"]
    assert all(0.5 <= f <= 1.5 for f in aug["factors"])
    assert set(aug["mappings"]) == set(MAPPINGS)
    for name, m in aug["mappings"].items():
        a, b = m["bootstrap"], m["scratch"]
        # (a): every transferred pose at most once plus its k re-trials; (b): budgeted with exactly (a)'s trials
        assert a["transferred"] == obj["transferred"]
        assert 0 < a["trials"] <= a["transferred"] * (1 + k)
        assert b["budget"] == a["trials"]
        assert a["trials"] <= b["trials"] <= a["trials"] * (1 + k), name  # the loop may overshoot by re-trials only
        assert 0 <= a["carried_over"] <= a["transferred"]
        assert 0.0 <= a["carried_over_fraction"] <= 1.0
        assert a["carried_over_fraction"] == pytest.approx(a["carried_over"] / a["transferred"])
        assert a["transfer_success"] == (a["carried_over"] >= 20)
        for r in (a, b):
            assert 0 <= r["robust"] <= r["successful"]
            if r["robust"]:
                assert r["evals_per_robust"] == pytest.approx(r["trials"] / r["robust"])
            else:
                assert r["evals_per_robust"] is None  # infinite, written as null
        if a["robust"] and b["robust"]:
            assert m["ratio"] == pytest.approx(a["evals_per_robust"] / b["evals_per_robust"])
    for name, s in obj["summary"].items():
        assert 0.0 <= s["carried_over_fraction"] <= 1.0 and 0.0 <= s["transfer_success_rate"] <= 1.0
        assert s["trials_a"] == aug["mappings"][name]["bootstrap"]["trials"]
    assert fig["average"][PIPELINE_MAPPING]["objects"] == 1


def test_transfer_bench_rejects_bad_options(capsys):
    assert main(["bench", "transfer", "--objects", "cube_5cm", "--mappings", "sideways", "--quiet"]) == 2
    assert "sideways" in capsys.readouterr().err
    assert main(["bench", "transfer", "--objects", "no_such_object", "--quiet"]) == 2
