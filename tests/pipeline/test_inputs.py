"""Settings that must reach the simulation unchanged, and inputs refused before anything is written."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from qdgset.errors import ConfigError
from qdgset.pipeline.config import load_config
from qdgset.pipeline.lock import LOCK_NAME
from qdgset.pipeline.runner import generate

from .conftest import write_toml


def _box_dataset(tmp_path: Path) -> Path:
    root = tmp_path / "ds"
    (root / "meshes").mkdir(parents=True)
    trimesh.creation.box(extents=(0.04, 0.05, 0.06)).export(root / "meshes" / "box.obj")
    return root


@pytest.mark.parametrize("friction", [0.0, 0.35])
def test_configured_friction_reaches_the_object_even_zero(tmp_path, friction):
    from qdgset.pipeline.objecttask import TaskSettings, object_task
    from qdgset.pipeline.tasks import prepare_for_task

    root = _box_dataset(tmp_path)
    settings = TaskSettings(method="contact-me-scs", protocol="qdg-shake", budget=10, seed=0, friction=friction)
    common = dict(name="box", mesh_file="meshes/box.obj", mesh_sha256="", mass=0.1, source="folder", method="contact-me-scs",
                  budget=10, seed=0, protocol="qdg-shake", core_object=None, augmentation_index=None, augmentation=None)
    legacy = SimpleNamespace(**common, extra={"friction": friction, "dr_trials": 3}, task_json=None)  # a v1 catalog row
    typed = SimpleNamespace(**common, extra={}, task_json=settings.to_json())
    for rec in (legacy, typed):
        task = object_task(rec, root)
        assert task.settings.friction == friction and task.settings.robust_k == 3
        obj = prepare_for_task(task)
        assert obj.friction == friction  # 0 used to become 1.0 (`friction or 1.0`)


def test_missing_friction_defaults_to_one(tmp_path):
    from qdgset.pipeline.objecttask import ObjectTask, TaskSettings
    from qdgset.pipeline.tasks import prepare_for_task

    root = _box_dataset(tmp_path)
    task = ObjectTask(name="box", root=str(root), mesh_file="meshes/box.obj", mesh_sha256="", mass=0.1, source="folder",
                      settings=TaskSettings(method="contact-me-scs", protocol="qdg-shake", budget=10, seed=0))
    assert prepare_for_task(task).friction == 1.0


def test_task_settings_round_trip_through_the_catalog(tmp_path):
    """The typed task is stored as a versioned JSON column and read back into the same type."""
    from qdgset.dataset.catalog import create_catalog
    from qdgset.pipeline.config import GenerateConfig
    from qdgset.pipeline.objecttask import TASK_VERSION, TaskSettings, object_task

    cfg = GenerateConfig(budget=123, dr_trials=2, quality_trials=4, friction=0.0, density=500.0)
    settings = TaskSettings.from_config(cfg, method="contact-me-scs", seed=7, core=True)
    assert settings.budget == 123 and settings.robust_k == 2 and settings.final_dr == 4 and settings.friction == 0.0
    with create_catalog(tmp_path / "ds") as cat:
        cat.add_object("box", "meshes/box.obj", "0" * 64, task_json=settings.to_json(), budget=123, seed=7)
        rec = cat.get("box")
    assert rec.task["task_version"] == TASK_VERSION
    assert object_task(rec, tmp_path / "ds").settings == settings
    newer = settings.to_json().replace(f'"task_version": {TASK_VERSION}', '"task_version": 99')
    with pytest.raises(ValueError, match="newer than this qdgset"):
        TaskSettings.from_json(newer)


def test_a_missing_source_root_leaves_no_dataset_folder(tmp_path):
    cfg = write_toml(tmp_path / "job.toml", tmp_path / "no_such_objects")
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match="no_such_objects"):
        generate(load_config(cfg), out, workers=0, progress=False, quiet=True)
    assert not out.exists()


def test_an_empty_source_leaves_no_dataset_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    cfg = write_toml(tmp_path / "job.toml", tmp_path / "empty")
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match="no objects"):
        generate(load_config(cfg), out, workers=0, progress=False, quiet=True)
    assert not out.exists()


def test_an_unwritable_out_is_refused_before_any_work(tmp_path, boxes):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    cfg = write_toml(tmp_path / "job.toml", boxes)
    with pytest.raises(ConfigError, match="a_file"):
        generate(load_config(cfg), blocker / "out", workers=0, progress=False, quiet=True)


def test_the_lock_file_is_removed_after_a_run(tmp_path, boxes):
    for f in ("box_b.obj", "box_c.obj"):
        (boxes / f).unlink()
    out = tmp_path / "out"
    generate(load_config(write_toml(tmp_path / "job.toml", boxes, k=0)), out, workers=0, progress=False, quiet=True)
    assert not (out / LOCK_NAME).exists()
    assert (out / "catalog.sqlite").is_file()


def test_lock_is_released_and_taken_again(tmp_path):
    from qdgset.pipeline.lock import dataset_lock

    out = tmp_path / "out"
    with dataset_lock(out):
        assert (out / LOCK_NAME).is_file()
    assert not (out / LOCK_NAME).exists()
    with dataset_lock(out):  # a later driver gets it
        with pytest.raises(ConfigError, match="another 'qdgset generate'"):
            with dataset_lock(out):
                pass
    assert not (out / LOCK_NAME).exists()


def test_friction_zero_is_a_valid_config_setting(tmp_path, boxes):
    cfg = load_config(write_toml(tmp_path / "job.toml", boxes, friction=0.0))
    assert cfg.friction == 0.0 and cfg.result_settings()["friction"] == 0.0
    assert np.isfinite(cfg.friction)


@pytest.mark.slow  # worker processes or a subprocess run: seconds each; CI runs it
def test_generate_prints_progress_lines_in_a_log(tmp_path, boxes):
    import os
    import subprocess

    from .conftest import env, qdgset_exe

    for f in ("box_b.obj", "box_c.obj"):
        (boxes / f).unlink()
    cfg = write_toml(tmp_path / "job.toml", boxes, k=1)
    e = dict(env(), QDGSET_PROGRESS_INTERVAL="0.5")
    r = subprocess.run(qdgset_exe() + ["generate", str(cfg), "--out", str(tmp_path / "out"), "--workers", "0"],
                       capture_output=True, text=True, timeout=600, env=e)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("qdgset generate: objects")]
    assert lines, r.stderr
    last = lines[-1]
    assert "objects 2/2" in last and "trials" in last and "robust" in last and "ETA" in last
    # the printed summary says what the counts mean, with this run's numbers of re-trials
    assert "labels: robust = survived both shakes and P(hold probability >= 0.8 | its randomised re-trials) >= 0.9" in r.stdout
    assert "transfer: " in r.stdout and "(auto: 500 x budget / 5000 (budget 200))" in r.stdout
    assert "\x1b[" not in r.stderr and "Traceback" not in r.stderr
    assert os.path.exists(tmp_path / "out" / "run_summary.json")


def test_label_note_names_the_early_stop_of_the_default_method():
    from qdgset.cli.generate import label_note

    k3 = {"protocol": "qdg-shake@3"}  # the paper's k-of-k label
    lean = label_note({**k3, "dr_trials": 3, "method": "approach-robust"})
    assert "stop at its first drop" in lean and "dr_trials says how many ran" in lean
    assert "stop at" not in label_note({**k3, "dr_trials": 3, "method": "contact-me-scs"})
    assert "fraction of 10 randomised re-trials" in label_note({**k3, "dr_trials": 3, "quality_trials": 10, "method": "approach-robust"})
    assert "fraction of the 3" in label_note({**k3, "dr_trials": 3, "method": "no-such-method"})
    seq = label_note({"dr_trials": 3, "method": "approach-robust"})  # the default protocol's sequential label
    assert "P(hold probability >= 0.8" in seq and ">= 0.9" in seq and "sequential test" in seq
