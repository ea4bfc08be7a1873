"""qdgset bench scale: the synthetic dataset is a valid dataset, and the commands run on it."""

from __future__ import annotations

import json
import sys

import pytest

from qdgset.bench import scale
from qdgset.cli import main
from qdgset.dataset.catalog import open_catalog
from qdgset.dataset.graspfile import file_sha256, read_grasp_file
from qdgset.dataset.ops import merge_datasets

from dataset._helpers import make_dataset  # tests/ is on the path (the tests of each package are a package)


def test_replicated_dataset_is_valid(tmp_path):
    src = make_dataset(tmp_path / "src", names=("box", "box_aug0"))
    totals = scale.build(src, tmp_path / "syn", 5, 30, tmp_path)
    assert totals["objects"] == 5 and totals["grasps"] == 5 * 30
    with open_catalog(tmp_path / "syn") as cat:
        recs = cat.objects()
        assert [r.name for r in recs] == ["box_r00000", "box_aug0_r00000", "box_r00001", "box_aug0_r00001",
                                          "box_r00002"]
        assert recs[1].core_object == "box_r00000" and recs[3].core_object == "box_r00001"
        for r in recs:  # each copy names its own mesh and its checksums hold
            g = read_grasp_file(cat.absolute(r.grasp_file))
            assert len(g) == 30 == r.grasps and g.mesh_path() == cat.absolute(r.mesh_file) and g.obj.name == r.name
            assert file_sha256(cat.absolute(r.grasp_file)) == r.grasp_sha256 and r.summary is not None
    assert merge_datasets([tmp_path / "syn"], tmp_path / "m").objects == 5  # every check of a merge passes
    assert scale.build(src, tmp_path / "syn", 5, 30, tmp_path) == totals  # kept and reused


def test_measure_reports_time_memory_and_cpu():
    r = scale.measure([sys.executable, "-c", "x = bytearray(60_000_000); print('ok')"])
    assert r["rc"] == 0 and "ok" in r["output"]
    assert 60e6 < r["peak_rss"] < 200e6  # the command's own peak, not the bench's
    assert r["cpu_s"] is not None and r["wall_s"] > 0


@pytest.mark.slow
def test_bench_scale_runs_the_commands(tmp_path, capsys):
    src = make_dataset(tmp_path / "src", names=("a", "b", "c"))
    out = tmp_path / "scale.json"
    assert main(["bench", "scale", "--from", str(src), "--objects", "9", "--work", str(tmp_path / "w"),
                 "--commands", "info,subset,merge,export-zarr,iterator,load,read", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "merge" in text and "read_grasp_file:" in text
    data = json.loads(out.read_text())
    assert [c["command"] for c in data["commands"]] == ["info", "subset", "merge", "export-zarr", "iterator", "load"]
    assert all(c["rc"] == 0 for c in data["commands"])
    merge = next(c for c in data["commands"] if c["command"] == "merge")
    assert merge["grasps"] == data["totals"]["grasps"]  # the two halves make the whole
