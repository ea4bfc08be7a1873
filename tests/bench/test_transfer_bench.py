"""``qdgset bench transfer`` end to end on a built-in box with tiny budgets: figures produced and
consistent, runs kept and reused, bad options refused."""

from __future__ import annotations

import json

import pytest

from qdgset.bench.transfer import SHOWN_OUTCOMES, pool
from qdgset.cli import main
from qdgset.pipeline.bootstrap import CORE_CLASSES, DEFAULT_VARIANT, OUTCOMES, variant_name

VARIANTS = "paper,robust+screen,ranked+centre+depth+screen+search"


def _bench(tmp_path, *extra):
    out = tmp_path / "bench"
    return main(["bench", "transfer", "--objects", "cube_5cm", "--core-budget", "300", "--augmentations", "1", "--seeds", "1",
                 "--aug-budget", "400", "--threshold", "20", "--variants", VARIANTS, "--quiet", "--out", str(out),
                 # k of k (@3): the bounds below are 1 + k trials a grasp; @4's transfers: test_transfer_variants.py
                 "--protocol", "qdg-shake@3", "--json", str(tmp_path / "t.json"), *extra]), out


@pytest.mark.slow  # three short searches and their scratch runs: about a minute; CI runs it
def test_transfer_bench_figures_are_consistent_and_runs_are_reused(tmp_path, capsys):
    rc, out = _bench(tmp_path)
    assert rc == 0
    text = capsys.readouterr().out
    assert "qdgset bench transfer" in text and "cube_5cm" in text and "Where the transferred poses" in text
    fig = json.loads((tmp_path / "t.json").read_text())
    assert fig == json.loads((out / "summary.json").read_text())
    assert set(fig["variants"]) == {variant_name(v) for v in VARIANTS.split(",")}
    assert fig["best_variant"] in fig["variants"]
    k = fig["settings"]["robust_k"]
    for name, v in fig["variants"].items():
        p = v["pooled"]
        assert p["runs"] == 1 and 0 <= p["robust_a"] <= p["trials_a"] and 0 <= p["robust_b"] <= p["trials_b"]
        if p["robust_a"] and p["robust_b"]:
            assert p["gain"] == pytest.approx((p["trials_b"] / p["robust_b"]) / (p["trials_a"] / p["robust_a"]))
        oc = p["outcomes"]
        assert set(oc["poses"]) == set(CORE_CLASSES) and set(SHOWN_OUTCOMES) == set(OUTCOMES)
        assert sum(sum(c.values()) for c in oc["poses"].values()) == p["candidates"]
        for axis in ("closing", "approach"):
            assert sum(sum(b.values()) for b in oc["by_stretch"][axis].values()) == p["candidates"]
        assert sum(sum(c.values()) for c in oc["trials"].values()) == p["transfer_trials"] <= p["trials_a"]
        assert p["transferred"] <= p["candidates"] - p["screened"]
        (aug,) = v["per_augmentation"]
        assert all(0.5 <= f <= 1.5 for f in aug["factors"])
        if "+search" in name:
            assert p["trials_a"] >= 400 and p["trials_b"] >= 400  # both spent the augmentation budget
        else:
            assert p["transfer_trials"] == p["trials_a"] <= p["transferred"] * (1 + k)  # stopped after the transfer
            assert p["trials_a"] <= p["trials_b"] <= p["trials_a"] * (1 + k)  # scratch given (a)'s trials; overshoot by re-trials only
    # every run was kept: a resumed bench runs nothing and prints the same figures
    lines = sum(len(p.read_text().splitlines()) for p in (out / "runs").glob("*.jsonl"))
    assert lines == 3 + 3  # three transfers, three scratch runs (one budget each)
    assert list((out / "cores").glob("*.npz"))
    rc, _ = _bench(tmp_path, "--resume")
    assert rc == 0
    assert sum(len(p.read_text().splitlines()) for p in (out / "runs").glob("*.jsonl")) == lines
    again = json.loads((tmp_path / "t.json").read_text())
    assert again["variants"] == fig["variants"]


def test_pool_sums_runs():
    oc = {"poses": {"robust": {"robust": 2}}, "trials": {"robust": {"robust": 8}}, "by_stretch": {}}
    tr = {"candidates": 3, "transferred": 2, "screened": 1, "collision_queries": 3, "transfer_trials": 8, "carried_over": 2,
          "success": True, "outcomes": oc}
    core = {"trials": 100, "robust": 4}
    row = {"object": "o", "seed": 0, "a": {"trials": 40, "robust": 8, "robust_samples": 8, "cpu_s": 4.0, "transfer": tr, "core": core},
           "b": {"trials": 40, "robust": 4, "cpu_s": 4.0}}
    p = pool([row, {**row, "index": 1}])
    assert p["trials_a"] == 80 and p["robust_a"] == 16 and p["gain"] == pytest.approx(2.0)
    assert p["outcomes"]["poses"]["robust"]["robust"] == 4 and p["screened"] == 2
    # the job pays the object's core search once, for both augmentations: (100 + 80) / (4 + 16)
    assert p["core_trials"] == 100 and p["job_trials_per_robust"] == pytest.approx(9.0)


def test_best_variant_is_the_cheapest_job_among_those_meeting_the_targets():
    """A stopping variant with the higher gain loses to one that searches on when the whole job,
    cores included, pays fewer trials per robust grasp; a variant missing a target never wins."""
    from qdgset.bench.transfer import best_variant

    def v(gain, job, meets=True):
        return {"pooled": {"gain": gain, "job_trials_per_robust": job}, "meets_targets": meets}

    summary = {"variants": {"stop": v(2.9, 10.0), "search": v(1.5, 9.0), "cheap_but_failing": v(0.9, 8.0, meets=False)}}
    assert best_variant(summary) == "search"
    assert best_variant({"variants": {"a": v(0.9, 8.0, False), "b": v(0.8, 7.0, False)}}) == "b"


def test_transfer_bench_rejects_bad_options(capsys):
    assert main(["bench", "transfer", "--objects", "cube_5cm", "--variants", "sideways", "--quiet"]) == 2
    assert "sideways" in capsys.readouterr().err
    assert main(["bench", "transfer", "--objects", "no_such_object", "--quiet"]) == 2
    assert main(["bench", "transfer", "--objects", "cube_5cm", "--aug-budget", "0", "--quiet"]) == 2
    assert main(["bench", "transfer", "--objects", "cube_5cm", "--resume", "--quiet"]) == 2  # needs --out
    assert variant_name("default") == variant_name(DEFAULT_VARIANT)
