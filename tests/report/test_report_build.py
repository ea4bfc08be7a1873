"""`qdgset report`: every figure written, titled and labelled; a self-contained HTML page; graceful
"not recorded" panels; the readers of rescale factors and search histories."""

from __future__ import annotations

import json
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from qdgset.cli import main
from qdgset.dataset.folder import Dataset
from qdgset.report import figures as F
from qdgset.report.build import build_report
from qdgset.report.data import collect
from qdgset.report.history import LogIndex, find_history, from_records

from ._synth import synth_grasps

MAIN_FIGURES = ("objects_per_source", "core_vs_augmented", "object_sizes", "grasps_per_object",
                "quality_core_vs_augmented", "hold_core_vs_augmented", "transfer_success", "sample_efficiency")


def _png_ok(path: Path) -> None:
    from PIL import Image

    assert path.is_file() and path.stat().st_size > 5000, path
    img = np.asarray(Image.open(path).convert("RGB"), dtype=float)
    assert img.shape[0] > 200 and img.shape[1] > 300, (path, img.shape)
    assert img.std() > 10, f"{path} looks blank"


@pytest.fixture(scope="module")
def report(synth_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("report_out")
    t0 = time.perf_counter()
    html = build_report(synth_dataset, out, transfer_threshold=100, max_archives=8)
    return html, time.perf_counter() - t0


def test_report_writes_every_figure_and_a_self_contained_page(report):
    html_path, elapsed = report
    out = html_path.parent
    assert elapsed < 60, f"report took {elapsed:.1f} s"
    for key in MAIN_FIGURES:
        _png_ok(out / f"{key}.png")
    archives = sorted(out.glob("archive_*.png"))
    assert len(archives) == 8  # the cap, with both sources represented
    assert any("sn_" in p.name for p in archives) and any("_aug" in p.name for p in archives)
    for p in archives:
        _png_ok(p)
    text = html_path.read_text(encoding="utf-8")
    assert not re.search(r"(?i)https?://", text), "the page must not reference any host"
    assert not re.search(r"(?i)<(script|link|iframe)\b", text), "no scripts, styles or frames from files"
    assert not re.search(r'(?i)\b(src|href)\s*=\s*"(?!data:|#)', text), "every src/href is inline or a fragment"
    imgs = re.findall(r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    assert len(imgs) == len(list(out.glob("*.png")))
    import base64

    assert all(base64.b64decode(b)[:8] == b"\x89PNG\r\n\x1a\n" for b in imgs)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["totals"]["objects"] == 16 and summary["totals"]["failed"] == 1
    assert summary["transfer"]["threshold"] == 100
    assert "MeshError: synthetic failure" in text  # failed objects are listed with their error


CATEGORICAL = ("source", "object kind")


def _axes_of(fig):
    return [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]


def test_every_panel_is_titled_and_labelled_with_units(synth_dataset):
    s = collect(synth_dataset)
    figs = [F.objects_per_source(s), F.core_vs_augmented(s), F.object_sizes(s), F.grasps_per_object(s),
            F.quality_core_vs_augmented(s), F.hold_core_vs_augmented(s), F.transfer_success(s, 100),
            F.sample_efficiency(s)]
    o = s.by_name()["ycb_box"]
    from qdgset.report.data import load_mesh_arrays, read_descriptors

    d, q, succ, mesh_file, scale = read_descriptors(o.grasp_path)
    v, f = load_mesh_arrays((o.grasp_path.parent / mesh_file).resolve(), scale)
    figs.append(F.archive_map("ycb_box", d[succ], q[succ], v, f))
    for fig in figs:
        for ax in _axes_of(fig):
            title = ax.get_title() or (fig._suptitle.get_text() if fig._suptitle else "")
            assert title, fig
            for label in (ax.get_xlabel(), ax.get_ylabel()):
                assert label, title
                if not label.startswith(CATEGORICAL):  # numeric axes say their unit
                    assert "(" in label and ")" in label, (title, label)
        for cb in (ax for ax in fig.axes if ax.get_label() == "<colorbar>"):
            assert "(" in cb.get_ylabel()


def test_sizes_before_and_after_rescaling(synth_dataset):
    s = collect(synth_dataset).by_name()
    mug = s["sn_mug"]
    assert mug.rescale_factor == pytest.approx(0.5)
    assert mug.size_before == pytest.approx(mug.size_after / 0.5)
    assert s["ycb_box"].size_before is None and s["ycb_box"].size_after == pytest.approx(np.linalg.norm([0.06, 0.09, 0.16]))


def test_histories_from_grasp_file_and_run_logs(synth_dataset):
    s = collect(synth_dataset).by_name()
    assert s["ycb_box"].history is not None and "run/history" in s["ycb_box"].history.where
    can = s["ycb_can"].history
    assert can is not None and can.where.endswith("ycb_can.jsonl") and len(can) == 10  # the start event is skipped
    assert np.all(np.diff(can.evaluations) > 0) and can.successes is not None
    assert s["sn_mug"].history is None


def test_shared_run_log_and_columns(tmp_path):
    (tmp_path / "logs").mkdir()
    lines = [{"object": "a", "generation": g, "evals": 100 * g, "n_robust": g} for g in range(5)]
    lines += [{"object": "b", "generation": 0, "evals": 50, "n_robust": 1}, {"object": "a", "event": "done"}]
    (tmp_path / "logs" / "generate.jsonl").write_text("\n".join(json.dumps(r) for r in lines) + "\n{truncated")
    idx = LogIndex(tmp_path)
    h = find_history(idx, "a", None)
    assert h is not None and list(h.robust) == [0, 1, 2, 3, 4] and h.successes is None
    assert len(find_history(idx, "b", None)) == 1 and find_history(idx, "c", None) is None
    assert from_records([{"foo": 1}], "x") is None
    # the search loop's GenerationReport.as_dict() records, as a run/history JSON attribute would hold them
    gen = [{"generation": g, "evaluated": 500, "evaluations_total": 600 * (g + 1), "evaluations_valid_first": 500 * (g + 1),
            "filled": 40 * g, "successful": 10 * g, "robust": 3 * g, "qd_score": 12.0 * g, "elapsed_s": 1.0} for g in range(4)]
    h = from_records(gen, "x")
    assert list(h.evaluations) == [600, 1200, 1800, 2400] and list(h.robust) == [0, 3, 6, 9]
    assert list(h.successes) == [0, 10, 20, 30]


def test_report_degrades_when_nothing_optional_is_recorded(tmp_path):
    """One core object, no augmentations, no rescale factors, no history, quality never measured."""
    root = tmp_path / "plain"
    mesh = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    with Dataset.create(root) as ds:
        ds.add_mesh("cube", mesh, source="procedural", mass=0.1)
        g = synth_grasps(mesh, 40, seed=3)
        g.labels["quality"][:] = np.nan
        ds.write_grasps("cube", g)
    html = build_report(root)
    assert html == root / "report" / "index.html"
    for key in MAIN_FIGURES:
        _png_ok(html.parent / f"{key}.png")
    s = collect(root)
    for fig in (F.sample_efficiency(s), F.transfer_success(s), F.quality_core_vs_augmented(s),
                F.hold_core_vs_augmented(s)):
        assert any(ax.get_gid() == "not-recorded" for ax in fig.axes)
    # nothing rescaled: one panel of the stored sizes, not an empty "before" box (issue 9, item 6)
    sizes = F.object_sizes(s)
    assert len(sizes.axes) == 1 and sizes.axes[0].get_gid() != "not-recorded"
    assert "no object of this dataset was rescaled" in sizes.axes[0].get_title()
    sizes.canvas.draw()
    assert len([t for t in sizes.axes[0].get_xticklabels() if t.get_text()]) >= 3  # not one lone log tick
    text = html.read_text()
    assert "not recorded" in text.lower()
    assert len(list(html.parent.glob("archive_*.png"))) == 1  # drawn with grey "not measured" dots


def test_report_on_an_empty_dataset(tmp_path):
    with Dataset.create(tmp_path / "empty"):
        pass
    html = build_report(tmp_path / "empty")
    assert html.is_file() and "0" in html.read_text()


def _copy(synth_dataset, tmp_path, name="copy"):
    root = tmp_path / name
    shutil.copytree(synth_dataset, root)
    shutil.copytree(synth_dataset.parent / f"_meshes_{synth_dataset.name}", tmp_path / f"_meshes_{root.name}")
    return root


def test_unreadable_grasp_file_becomes_a_warning(synth_dataset, tmp_path):
    root = _copy(synth_dataset, tmp_path)
    with Dataset.open(root) as ds:  # a row of an older catalog: no summary, the report reads the file
        ds.catalog.update("ycb_can", summary_json=None)
    (root / "grasps" / "ycb_can.h5").write_bytes(b"not hdf5")
    html = build_report(root, transfer_threshold=100, max_archives=0)
    warnings = json.loads((html.parent / "summary.json").read_text())["warnings"]
    assert any("ycb_can" in w for w in warnings)


def test_report_draws_from_the_catalog_without_opening_grasp_files(synth_dataset, tmp_path):
    """Every per-dataset figure comes from the catalog's rows and summaries (docs/scale.md): the
    same PNGs with every grasp file unreadable, and the same as from the files themselves."""
    a = build_report(synth_dataset, tmp_path / "a", transfer_threshold=100, max_archives=0)
    root = _copy(synth_dataset, tmp_path)
    for p in (root / "grasps").glob("*.h5"):
        p.write_bytes(b"not hdf5")
    b = build_report(root, tmp_path / "b", transfer_threshold=100, max_archives=0)
    assert json.loads((b.parent / "summary.json").read_text())["warnings"] == []
    legacy = _copy(synth_dataset, tmp_path, "legacy")  # rows without summaries: read from the files
    with Dataset.open(legacy) as ds:
        for name in ds.catalog.names():
            ds.catalog.update(name, summary_json=None)
    c = build_report(legacy, tmp_path / "c", transfer_threshold=100, max_archives=0)
    for key in MAIN_FIGURES:
        png = (a.parent / f"{key}.png").read_bytes()
        assert png == (b.parent / f"{key}.png").read_bytes() == (c.parent / f"{key}.png").read_bytes(), key


def test_cli_report(synth_dataset, tmp_path, capsys):
    assert main(["report", str(synth_dataset), "--out", str(tmp_path / "r"), "--quiet", "--max-archives", "2"]) == 0
    assert capsys.readouterr().out.strip() == str(tmp_path / "r" / "index.html")
    assert len(list((tmp_path / "r").glob("archive_*.png"))) == 2
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "no such dataset folder" in capsys.readouterr().err
    assert main(["report", str(synth_dataset), "--out", str(tmp_path / "r2"), "--transfer-threshold", "0"]) == 2


def test_median_of_bootstrapped_single_generation_curves_is_drawn():
    """Bootstrapped objects stop after one generation: one point each. Their median used to be all
    NaN (interpolation with NaN outside each curve), so the legend named a line that was not drawn."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "All-NaN slice encountered"
        grid, med = F.median_curve([np.array([300.0]), np.array([450.0]), np.array([380.0])],
                                   [np.array([20.0]), np.array([40.0]), np.array([30.0])])
    assert len(grid) and np.isfinite(med).all()
    assert med[-1] == 30.0 and grid[0] == 300.0
    grid, med = F.median_curve([np.array([100.0, 200.0, 300.0]), np.array([100.0, 200.0])],
                               [np.array([1.0, 2.0, 3.0]), np.array([5.0, 7.0])])
    assert med[0] == 3.0 and med[-1] == 5.0  # a finished search keeps its count
    assert F.median_curve([], [])[0].size == 0
