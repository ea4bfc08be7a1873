"""One run record (qdgset.dataset.runrecord): `evaluate`, `search`, `generate` and `bench search`
write the same documented key set, older files read under the record's keys, and `merge` compares
the protocol settings of `generate`-made datasets."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh

from qdgset.cli import main
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.graspfile import read_grasp_file, read_run_attrs
from qdgset.dataset.ops import merge_datasets
from qdgset.dataset.runrecord import OPTIONAL_RUN_KEYS, RUN_ALIASES, RUN_KEYS, normalize_run
from qdgset.grippers import demo_poses
from qdgset.pipeline.config import parse_config
from qdgset.pipeline.runner import generate
from qdgset.sim import protocol as protocol_mod

DOCS = Path(__file__).resolve().parents[2] / "docs" / "file-format.md"
FAST = "qdg-shake-fast"


def _keys_ok(run: dict, where: str) -> None:
    keys = set(run)
    assert set(RUN_KEYS) <= keys, f"{where}: missing {sorted(set(RUN_KEYS) - keys)}"
    assert keys - set(RUN_KEYS) <= set(OPTIONAL_RUN_KEYS), f"{where}: undocumented {sorted(keys - set(RUN_KEYS) - set(OPTIONAL_RUN_KEYS))}"
    for key in ("protocol_settings", "search_counters", "archive_stats", "history", "emitters"):
        json.loads(run[key])


@pytest.fixture
def box(tmp_path) -> Path:
    p = tmp_path / "objects" / "box.obj"
    p.parent.mkdir()
    trimesh.creation.box(extents=(0.04, 0.05, 0.06)).export(p)
    return p


def _generate(out: Path, root: Path, **kw) -> dict:
    cfg = parse_config({"budget": 120, "batch_size": 60, "dr_trials": 1, "protocol": FAST, "augmentation": {"count": 0},
                        "sources": [{"kind": "folder", "root": str(root)}], **kw})
    return generate(cfg, out, workers=0, progress=False, quiet=True, report=False)


def test_every_producer_writes_the_documented_key_set(tmp_path, box, capsys):
    poses = tmp_path / "poses.npy"
    np.save(poses, demo_poses(trimesh.load(box), 30, np.random.default_rng(0)))
    files = {}
    for engine in ("mujoco", "pybullet"):
        files[f"evaluate:{engine}"] = tmp_path / f"eval_{engine}.h5"
        assert main(["evaluate", str(box), str(poses), "--mass", "0.1", "--dr", "1", "--protocol", FAST,
                     "--engine", engine, "--out", str(files[f"evaluate:{engine}"])]) == 0
    files["search"] = tmp_path / "search.h5"
    assert main(["search", str(box), "--mass", "0.1", "--budget", "100", "--batch", "50", "--protocol", FAST,
                 "--quiet", "--out", str(files["search"])]) == 0
    _generate(tmp_path / "gen", box.parent)
    files["generate"] = tmp_path / "gen" / "grasps" / "box.h5"
    for where, path in files.items():
        _keys_ok(read_run_attrs(path), where)
    assert read_run_attrs(files["evaluate:pybullet"])["engine"] == "pybullet"
    gen = read_run_attrs(files["generate"])
    assert json.loads(gen["task"])["settings"]["robust_k"] == 1 and gen["settings_hash"]
    out = tmp_path / "bench"
    assert main(["bench", "search", "--objects", "box", "--methods", "antipodal", "--budget", "40", "--seeds", "1",
                 "--protocol", FAST, "--judge", "none", "--out", str(out)]) == 0
    rec = json.loads((out / "results.jsonl").read_text().splitlines()[0])
    _keys_ok(rec["run"], "bench search")
    capsys.readouterr()


def test_documented_keys_are_in_the_file_format_doc():
    text = DOCS.read_text()
    missing = [k for k in RUN_KEYS + OPTIONAL_RUN_KEYS if f"`{k}`" not in text]
    assert not missing, f"docs/file-format.md does not document {missing}"


def test_older_files_read_under_the_record_keys():
    """Older keys read under the record's names, and every file written before labels were
    versioned reads as k of k with its robust_k (record version 3 writes ``robust_label``)."""
    from qdgset.sim.label import RobustRule

    k3 = RobustRule(kind="k-of-k", k=3).to_json()
    old_search = {"method": "m", "protocol_json": "{}", "counters": "{}", "archive": "{}"}
    assert set(normalize_run(old_search)) == {"method", "robust_label", *RUN_ALIASES.values()}
    old_generate = {"dr_trials": 3, "quality_trials": 3, "protocol_settings": "{}"}
    assert normalize_run(old_generate) == {"robust_k": 3, "final_dr": 0, "protocol_settings": "{}", "robust_label": k3}
    assert normalize_run({"dr_trials": 3, "quality_trials": 10})["final_dr"] == 10
    new = {"record_version": 2, "counters": "kept as it is", "robust_k": 5}
    assert normalize_run(new) == {**new, "robust_label": RobustRule(kind="k-of-k", k=5).to_json()}
    v3 = {"record_version": 3, "robust_label": "{}"}
    assert normalize_run(v3) == v3


@pytest.mark.slow
def test_merge_refuses_generate_datasets_whose_protocol_settings_differ(tmp_path, box, monkeypatch):
    other = tmp_path / "other"
    other.mkdir()
    trimesh.creation.box(extents=(0.03, 0.04, 0.06)).export(other / "brick.obj")
    _generate(tmp_path / "a", box.parent)
    proto = protocol_mod.get_protocol(FAST)
    # the same protocol name and version with one setting changed (as a modified build would label)
    monkeypatch.setitem(protocol_mod.PROTOCOLS, proto.id, replace(proto, shake_distance=proto.shake_distance * 0.5))
    monkeypatch.setitem(protocol_mod.LATEST, proto.name, protocol_mod.PROTOCOLS[proto.id])
    _generate(tmp_path / "b", other)
    monkeypatch.undo()
    assert read_grasp_file(tmp_path / "a" / "grasps" / "box.h5").run["protocol"] == \
        read_grasp_file(tmp_path / "b" / "grasps" / "brick.h5").run["protocol"]
    with pytest.raises(DatasetError, match="different protocols.*settings"):
        merge_datasets([tmp_path / "a", tmp_path / "b"], tmp_path / "m")
    assert merge_datasets([tmp_path / "a", tmp_path / "b"], tmp_path / "m", allow_mixed_protocols=True).objects == 2


def test_the_archive_grid_side_is_stored_in_metres():
    """``archive_stats`` stored the grid's side as ``int(metres)``, i.e. 0, so a reader could not
    place a wrist in its voxel (``qdgset bench retest`` counts voxels from it)."""
    from types import SimpleNamespace

    from qdgset.dataset.runrecord import archive_record
    from qdgset.search.archive import GridArchive

    a = GridArchive(np.zeros(3), 0.317, 0)
    rec = archive_record(SimpleNamespace(archive=a))
    assert rec["side"] == pytest.approx(a.side) and rec["side"] > 0.3
