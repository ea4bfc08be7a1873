"""The hold estimates panel: the catalog summary's ``hold`` (only where the file has
``hold_estimate``), the figure's counts, and "not recorded" for files and summaries without them."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh

from qdgset.dataset.folder import Dataset
from qdgset.dataset.summary import QUALITY_EDGES, SUMMARY_VERSION, grasp_summary
from qdgset.report import figures as F
from qdgset.report.build import build_report
from qdgset.report.data import collect

from ._synth import synth_grasps

N = 80


def _expected(g) -> np.ndarray:
    """The hold estimates the report should count: the successes', NaN left out."""
    est = np.asarray(g.labels["hold_estimate"], float)[np.asarray(g.labels["success"]).astype(bool)]
    return est[np.isfinite(est)]


@pytest.fixture(scope="module")
def hold_dataset(tmp_path_factory):
    """Source ``new``: a core object (hold estimates on a few levels) and its augmentation (more
    distinct values than the summary keeps as levels: a histogram); source ``old``: a core object
    whose file has no hold estimates (written before qdg-shake@4). Returns (root, grasp sets)."""
    root = tmp_path_factory.mktemp("hold") / "ds"
    box = trimesh.creation.box(extents=(0.05, 0.07, 0.1))
    D = np.diag([1.2, 0.8, 1.0])
    aug = box.copy().apply_transform(np.diag([*np.diag(D), 1.0]))
    made = {"core": synth_grasps(box, N, seed=11, hold="levels"),
            "core_aug000": synth_grasps(aug, 2 * N, seed=12, p_success=0.95, hold="continuous"),
            "legacy": synth_grasps(box, N, seed=13)}
    with Dataset.create(root) as ds:
        ds.add_mesh("core", box, source="new", mass=0.1)
        ds.add_mesh("core_aug000", aug, source="new", mass=0.1, core_object="core", augmentation=D,
                    augmentation_index=0)
        ds.add_mesh("legacy", box, source="old", mass=0.1)
        for name, g in made.items():
            ds.write_grasps(name, g)
    return root, made


def test_summary_has_hold_only_where_the_file_has_hold_estimates(hold_dataset):
    _root, made = hold_dataset
    s = grasp_summary(made["core"])
    assert s["v"] == SUMMARY_VERSION == 2
    est = _expected(made["core"])
    assert sum(s["hold"]["counts"]) == est.size > 0
    assert np.dot(s["hold"]["levels"], s["hold"]["counts"]) == pytest.approx(est.sum())
    aug = grasp_summary(made["core_aug000"])["hold"]  # many distinct values: a histogram
    assert aug["n"] == _expected(made["core_aug000"]).size and len(aug["hist"]) == len(QUALITY_EDGES) - 1
    assert "hold" not in grasp_summary(made["legacy"])
    assert "quality" in grasp_summary(made["legacy"])


def _legend_counts(fig) -> dict[str, int]:
    out = {}
    for ax in fig.axes:
        for t in ax.get_legend().get_texts():
            kind, rest = t.get_text().split(" (", 1)
            out[f"{ax.get_title()}|{kind}"] = int(rest.split()[0])
    return out


def test_hold_figure_draws_the_counts_of_the_successes(hold_dataset):
    root, made = hold_dataset
    s = collect(root)
    by = s.by_name()
    for name in ("core", "core_aug000"):
        assert by[name].hold_n == _expected(made[name]).size
    assert by["legacy"].hold_n == 0 and not by["legacy"].hold_unknown
    fig = F.hold_core_vs_augmented(s)
    assert len(fig.axes) == 1  # the old source has no hold estimates: no panel of its own
    ax = fig.axes[0]
    assert ax.get_title() == "hold estimate: new"
    assert ax.get_xlabel().replace("\n", " ") == "hold estimate (posterior mean of the hold probability, 0-1)"
    assert _legend_counts(fig) == {"hold estimate: new|core": _expected(made["core"]).size,
                                   "hold estimate: new|augmented": _expected(made["core_aug000"]).size}
    # binned on QUALITY_EDGES: the group counts are the histogram of the raw estimates
    for name in ("core", "core_aug000"):
        n, total, counts = F._quality_group([by[name]], None, "hold")
        raw = _expected(made[name])
        assert n == raw.size and counts.tolist() == np.histogram(raw, bins=QUALITY_EDGES)[0].tolist()
        if name == "core":
            assert total == pytest.approx(raw.sum())
    # the quality panel still has both sources
    assert len(F.quality_core_vs_augmented(s).axes) == 2


def test_hold_from_grasp_files_where_rows_have_no_summary(hold_dataset, tmp_path):
    root, _made = hold_dataset
    a = collect(root).by_name()
    copy = tmp_path / "nosummary"
    shutil.copytree(root, copy)
    with Dataset.open(copy) as ds:
        for name in ds.catalog.names():
            ds.catalog.update(name, summary_json=None)
    b = collect(copy).by_name()
    for name in a:
        assert b[name].hold_n == a[name].hold_n
        assert np.histogram(b[name].values("hold"), bins=QUALITY_EDGES)[0].tolist() == \
            np.histogram(a[name].values("hold"), bins=QUALITY_EDGES)[0].tolist()


def test_version_1_summaries_and_old_files_say_not_recorded(hold_dataset, tmp_path):
    root, made = hold_dataset
    old = tmp_path / "old"
    shutil.copytree(root, old)
    with Dataset.open(old) as ds:  # summaries written before hold estimates: v 1, no "hold"
        for name in ds.catalog.names():
            rec = ds.catalog.get(name)
            summary = {k: v for k, v in rec.summary.items() if k != "hold"} | {"v": 1}
            ds.catalog.update(name, summary_json=json.dumps(summary))
    s = collect(old)
    assert all(o.hold_unknown and o.hold_n == 0 for o in s.done())
    fig = F.hold_core_vs_augmented(s)
    assert [ax.get_gid() for ax in fig.axes] == ["not-recorded"]
    assert fig.axes[0].get_title() == "hold estimates, core vs augmented"
    assert "3 objects' catalog summaries predate" in " ".join(t.get_text() for t in fig.axes[0].texts)
    html = build_report(old, tmp_path / "r", max_archives=0)
    text = html.read_text(encoding="utf-8")
    assert 'id="hold_core_vs_augmented"' in text and "Hold estimates, core vs augmented" in text
    assert "the catalog summaries of 3 objects predate hold estimates" in text
    assert (html.parent / "hold_core_vs_augmented.png").is_file()


def test_report_without_any_hold_estimate_builds(tmp_path):
    """Files written before qdg-shake@4: the report builds and the panel says "not recorded"."""
    root = tmp_path / "plain"
    mesh = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    with Dataset.create(root) as ds:
        ds.add_mesh("cube", mesh, source="procedural", mass=0.1)
        ds.write_grasps("cube", synth_grasps(mesh, 40, seed=3))
    s = collect(root)
    assert not s.objects[0].hold_unknown
    fig = F.hold_core_vs_augmented(s)
    assert [ax.get_gid() for ax in fig.axes] == ["not-recorded"]
    text = " ".join(t.get_text() for t in fig.axes[0].texts)
    assert text.startswith("not recorded") and "predate" not in text
    html = build_report(root, max_archives=0)
    page = html.read_text(encoding="utf-8")
    assert "Hold estimates, core vs augmented" in page and "Hold estimates: not recorded" in page
    totals = json.loads((html.parent / "summary.json").read_text())["totals"]
    assert totals["objects_with_hold_estimates"] == 0 and totals["objects_hold_unknown"] == 0
