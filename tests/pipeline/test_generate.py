"""``qdgset generate``: determinism, resume after SIGKILL, failures recorded, settings checked."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from qdgset.errors import ConfigError
from qdgset.pipeline.config import load_config
from qdgset.pipeline.runner import SUMMARY_NAME, generate

from .conftest import assert_consistent, assert_same_dataset, env, qdgset_exe, write_toml


def _run(cfg_path: Path, out: Path, **kw) -> dict:
    kw.setdefault("workers", 0)
    return generate(load_config(cfg_path), out, progress=False, quiet=True, **kw)


def _status(out: Path) -> dict:
    import sqlite3

    p = out / "catalog.sqlite"
    if not p.exists():
        return {}
    try:
        con = sqlite3.connect(f"file:{p}?mode=ro", uri=True, timeout=5)
        try:
            return dict(con.execute("SELECT status, COUNT(*) FROM objects GROUP BY status").fetchall())
        finally:
            con.close()
    except sqlite3.Error:
        return {}


@pytest.mark.slow  # worker processes or a subprocess run: seconds each; CI runs it
def test_resume_after_sigkill_gives_the_same_dataset(tmp_path, boxes):
    (boxes / "box_c.obj").unlink()  # two core objects and their augmentations: the kill falls between them
    cfg = write_toml(tmp_path / "job.toml", boxes, k=1)
    ref = tmp_path / "ref"
    s = _run(cfg, ref)  # uninterrupted, in-process
    assert s["catalog"] == {"pending": 0, "running": 0, "done": 4, "failed": 0}
    assert s["dataset"]["core_done"] == 2 and s["dataset"]["augmented_done"] == 2
    assert_consistent(ref)

    out = tmp_path / "killed"
    cmd = qdgset_exe() + ["generate", str(cfg), "--out", str(out), "--workers", "1", "--quiet"]
    proc = subprocess.Popen(cmd, env=env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.time() + 240
        while time.time() < deadline and proc.poll() is None:
            st = _status(out)
            if st.get("done", 0) >= 1:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed: " + proc.stdout.read().decode()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    mid = _status(out)
    assert 1 <= mid.get("done", 0) < 4, mid

    rerun = subprocess.run(cmd, env=env(), capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    summary = json.loads((out / SUMMARY_NAME).read_text())
    assert summary["catalog"]["done"] == 4
    assert summary["this_run"]["objects_finished"] == 4 - mid["done"]  # nothing finished was redone
    assert_consistent(out)
    assert_same_dataset(ref, out)
    assert not [p for p in (out / "grasps").iterdir() if p.name.startswith(".")]  # no temporary leftovers

    # a further run finds nothing to do and changes nothing
    again = _run(cfg, out)
    assert again["this_run"]["objects_finished"] == 0
    assert_same_dataset(ref, out)


def test_failures_are_recorded_and_the_run_goes_on(tmp_path, boxes, monkeypatch):
    (boxes / "box_c.obj").unlink()
    (boxes / "garbage.stl").write_bytes(b"\x00\x13not a mesh" * 30)
    (boxes / "empty.obj").write_bytes(b"")
    import qdgset.pipeline.tasks as tasks

    real = tasks.prepare_for_task

    def flaky(task):
        if task.name == "box_b":
            raise RuntimeError("simulated crash in the search of box_b")
        return real(task)

    monkeypatch.setattr(tasks, "prepare_for_task", flaky)
    cfg = write_toml(tmp_path / "job.toml", boxes, k=1)
    out = tmp_path / "out"
    s = _run(cfg, out)
    from qdgset.dataset.catalog import open_catalog

    with open_catalog(out) as cat:
        st = {r.name: (r.status, r.error) for r in cat.objects()}
    assert st["box_a"][0] == st["box_a_aug000"][0] == "done"
    assert st["garbage"][0] == "failed" and "garbage.stl" in st["garbage"][1] and "STL" in st["garbage"][1]
    assert st["empty"][0] == "failed" and "empty" in st["empty"][1]
    assert st["box_b"][0] == "failed" and st["box_b"][1].startswith("RuntimeError: simulated crash in the search of box_b")
    assert st["box_b_aug000"][0] == "failed" and "core object box_b failed" in st["box_b_aug000"][1]
    assert s["catalog"]["failed"] == 4 and s["catalog"]["done"] == 2
    assert {f["name"] for f in s["failures"]} == {"garbage", "empty", "box_b", "box_b_aug000"}
    assert_consistent(out)

    # fixed (no crash) and retried: box_b and its augmentation finish, the garbage stays failed
    monkeypatch.setattr(tasks, "prepare_for_task", real)
    assert _run(cfg, out)["catalog"]["failed"] == 4  # without --retry-failed nothing is retried
    s2 = _run(cfg, out, retry_failed=True)
    assert s2["catalog"] == {"pending": 0, "running": 0, "done": 4, "failed": 2}
    assert_consistent(out)


@pytest.mark.slow  # worker processes or a subprocess run: seconds each; CI runs it
def test_same_seed_same_dataset_other_seed_differs(tmp_path, boxes):
    for f in ("box_b.obj", "box_c.obj"):
        (boxes / f).unlink()
    a, b = tmp_path / "a", tmp_path / "b"
    cfg = write_toml(tmp_path / "job.toml", boxes, k=1)
    _run(cfg, a)
    _run(cfg, b, workers=1)  # a worker process instead of in-process: same result
    assert_same_dataset(a, b)
    c = tmp_path / "c"
    _run(write_toml(tmp_path / "job2.toml", boxes, seed=4, k=0), c)  # the core object is enough to tell the seeds apart
    from .conftest import catalog_rows

    assert catalog_rows(a)["box_a"]["seed"] != catalog_rows(c)["box_a"]["seed"]


def test_other_settings_on_an_existing_dataset_are_refused(tmp_path, boxes):
    for f in ("box_b.obj", "box_c.obj"):
        (boxes / f).unlink()
    out = tmp_path / "out"
    _run(write_toml(tmp_path / "a.toml", boxes, k=0), out)
    with pytest.raises(ConfigError, match="other settings.*budget"):
        _run(write_toml(tmp_path / "b.toml", boxes, k=0, budget=300), out)


def test_augmentation_rows_and_transfer_provenance(tmp_path, boxes, monkeypatch):
    for f in ("box_b.obj", "box_c.obj"):
        (boxes / f).unlink()
    monkeypatch.chdir(tmp_path)
    # the paper's transfer (the default variant is tested in tests/pipeline/test_transfer_variants.py)
    s = _run(write_toml(tmp_path / "a.toml", boxes, k=2, extra='[transfer]\nvariant = "paper"'), Path("out"))  # a relative --out, as users type it
    out = tmp_path / "out"
    assert_consistent(out)
    from qdgset.dataset.catalog import open_catalog
    from qdgset.dataset.graspfile import read_grasp_file

    with open_catalog(out) as cat:
        core = cat.get("box_a")
        augs = cat.objects(kind="augmented")
        assert [r.name for r in augs] == ["box_a_aug000", "box_a_aug001"]
        for r in augs:
            assert r.core_object == "box_a" and r.bootstrap_from == "box_a" and r.status == "done"
            D = r.augmentation
            assert D.shape == (3, 3) and (D.diagonal() >= 0.5).all() and (D.diagonal() <= 1.5).all()
            g = read_grasp_file(out / r.grasp_file)
            assert g.run["core_object"] == "box_a" and g.run["bootstrap_from"] == "box_a"
            tr = r.extra["transfer"]
            assert tr["transferred"] == core.successes  # the core's success archive, each evaluated once
            # successes among the transferred poses; the file keeps one per voxel (the success archive)
            assert tr["carried_over"] >= r.successes > 0 and tr["threshold"] == 20  # auto: 500 x 200 / 5000
            # stopped after bootstrapping: one nominal trial per transferred pose plus DR re-trials
            assert r.evaluations_valid_first <= tr["transferred"]
    assert s["transfer"]["augmented"] == 2


def test_lock_refuses_a_second_driver(tmp_path, boxes):
    from qdgset.pipeline.lock import dataset_lock

    out = tmp_path / "out"
    with dataset_lock(out):
        with pytest.raises(ConfigError, match="another 'qdgset generate'"):
            _run(write_toml(tmp_path / "a.toml", boxes, k=0), out)


@pytest.mark.parametrize("variant", ["paper", "robust+screen", "default"])
def test_core_without_successes_gives_empty_augmentations(tmp_path, boxes, monkeypatch, variant):
    """Nothing to transfer: a variant that stops after the transfer (the paper's, robust+screen)
    leaves the augmentation empty; the default, which searches on, searches it from scratch."""
    import numpy as np

    from qdgset.dataset.graspfile import GraspSet

    for f in ("box_b.obj", "box_c.obj"):
        (boxes / f).unlink()
    # the core's success archive, as the transfer reads it, is empty
    monkeypatch.setattr(GraspSet, "success_archive", lambda self: self.select(np.zeros(len(self), bool)))
    out = tmp_path / "out"
    s = _run(write_toml(tmp_path / "a.toml", boxes, k=1, extra=f'[transfer]\nvariant = "{variant}"\n'), out)
    assert s["catalog"]["done"] == 2
    from qdgset.dataset.catalog import open_catalog

    with open_catalog(out) as cat:
        aug = cat.get("box_a_aug000")
        assert aug.extra["transfer"]["transferred"] == 0 and aug.extra["transfer"]["success"] is False
        if variant != "default":
            assert aug.grasps == 0 and aug.evaluations == 0
        else:
            assert aug.grasps > 0 and aug.evaluations > 0
    assert_consistent(out)


@pytest.mark.slow  # worker processes or a subprocess run: seconds each; CI runs it
def test_a_dead_local_worker_is_replaced_and_its_task_resubmitted(tmp_path, boxes):
    from qdgset.pipeline.executors import LocalExecutor
    from qdgset.pipeline.tasks import run_object

    from ._crash import crash_once

    for f in ("box_b.obj", "box_c.obj"):
        (boxes / f).unlink()
    markers = tmp_path / "markers"
    markers.mkdir()

    class CrashingPool(LocalExecutor):
        def submit(self, fn, arg, key):
            if fn is run_object:
                return super().submit(crash_once, (arg, str(markers), "box_a"), key)
            return super().submit(fn, arg, key)

    ex = CrashingPool(1)
    try:
        s = _run(write_toml(tmp_path / "a.toml", boxes, k=1), tmp_path / "out", executor=ex)
    finally:
        ex.close()
    assert (markers / "box_a.crashed").exists() and ex.restarts >= 1
    assert s["catalog"] == {"pending": 0, "running": 0, "done": 2, "failed": 0}
    assert s["this_run"]["resubmitted_lost_tasks"] >= 1
    assert_consistent(tmp_path / "out")


def test_a_catalog_with_a_bare_protocol_name_means_version_1(tmp_path, boxes):
    """Catalogs written before protocols were stored as NAME@VERSION hold 'qdg-shake', which then
    meant @1: such a dataset resumes under 'qdg-shake@1' and is refused under the bare name (now @2)."""
    import json

    from qdgset.dataset.catalog import open_catalog
    from qdgset.pipeline.runner import META_SETTINGS

    for f in ("box_b.obj", "box_c.obj"):
        (boxes / f).unlink()
    out = tmp_path / "out"
    v1 = write_toml(tmp_path / "a.toml", boxes, k=0, protocol="qdg-shake@1")
    _run(v1, out)
    with open_catalog(out) as cat:  # make it look like an older release wrote it
        settings = json.loads(cat.get_meta(META_SETTINGS))
        assert settings["protocol"] == "qdg-shake@1"
        settings["protocol"] = "qdg-shake"
        cat.set_meta(META_SETTINGS, settings)
    _run(v1, out)  # resumes: nothing to redo, no error
    with pytest.raises(ConfigError, match="other settings.*protocol"):
        _run(write_toml(tmp_path / "b.toml", boxes, k=0, protocol="qdg-shake"), out)
