"""``qdgset generate``: per-source size rescaling, ``[limits] object_timeout_s``, ``quality_trials``."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import trimesh

from qdgset.errors import ConfigError
from qdgset.pipeline.config import load_config, parse_config
from qdgset.pipeline.runner import generate

from .conftest import assert_consistent, write_toml


def _gen(cfg, out, **kw):
    kw.setdefault("workers", 0)
    return generate(cfg, out, progress=False, quiet=True, **kw)


@pytest.mark.parametrize(
    "data,needle",
    [
        ({"quality_trials": -1}, "quality_trials must be >= 0"),
        ({"limits": {"object_timeout": 3}}, "unknown key 'object_timeout'"),
        ({"limits": {"object_timeout_s": -1}}, "object_timeout_s must be a non-negative"),
        ({"sources": [{"kind": "builtin", "rescale": {"reference": []}}]}, "empty list"),
        ({"sources": [{"kind": "builtin", "rescale": {"reference": "nope.json"}}]}, "no such reference size file"),
        ({"sources": [{"kind": "builtin", "rescale": {"reference": [0.1], "measure": "volume"}}]}, "measure must be"),
        ({"sources": [{"kind": "builtin", "rescale": {"reference": "source:0"}}]}, "another source"),
        ({"sources": [{"kind": "builtin", "rescale": {"reference": "source:3"}}]}, "must name another source"),
    ],
)
def test_new_settings_are_checked(tmp_path, data, needle):
    with pytest.raises(ConfigError, match=needle):
        parse_config(data, base_dir=tmp_path)


def test_rescaled_source_sizes_follow_the_reference_and_are_recorded(tmp_path):
    src = tmp_path / "objs"
    src.mkdir()
    # "normalised" models (ShapeNet-like): all about 1 m across; the reference: hand-sized objects
    for i, e in enumerate([(0.5, 0.6, 0.6), (0.4, 0.4, 0.8), (0.6, 0.5, 0.5)]):
        trimesh.creation.box(extents=e).export(src / f"m{i}.obj")
    ref = [0.08, 0.10, 0.12]
    (tmp_path / "ref.json").write_text(json.dumps({"a": 0.08, "b": 0.10, "c": 0.12}))
    toml = tmp_path / "job.toml"
    toml.write_text(
        "seed = 1\nbudget = 60\nbatch_size = 60\ndr_trials = 1\n[augmentation]\ncount = 1\n"
        f'[[sources]]\nkind = "folder"\nroot = "{src.as_posix()}"\nrescale = {{ reference = "ref.json" }}\n'
    )
    cfg = load_config(toml)
    assert cfg.result_settings()["rescale"]["0"]["reference"] == str(tmp_path / "ref.json")
    out = tmp_path / "out"
    _gen(cfg, out)
    from qdgset.dataset.catalog import open_catalog

    with open_catalog(out) as cat:
        cores = cat.objects(kind="core")
        sizes = sorted(r.size for r in cores)
        np.testing.assert_allclose(sizes, sorted(ref), rtol=1e-6)  # quantile mapping onto 3 reference sizes
        for r in cores:
            f, before = r.extra["rescale_factor"], r.extra["size_before"]
            assert before == pytest.approx(r.size / f) and 0.05 < f < 0.2
    assert_consistent(out)
    # the report's size panel shows before and after
    from qdgset.report import figures as F
    from qdgset.report.data import collect

    fig = F.object_sizes(collect(out))
    assert len(fig.axes) == 2 and "3 rescaled" in fig.axes[0].get_title()


def test_reference_from_another_source(tmp_path):
    big, small = tmp_path / "big", tmp_path / "small"
    big.mkdir()
    small.mkdir()
    trimesh.creation.box(extents=(0.5, 0.5, 0.5)).export(big / "b.obj")
    trimesh.creation.box(extents=(0.03, 0.04, 0.05)).export(small / "s.obj")
    cfg = parse_config({"budget": 40, "batch_size": 40, "dr_trials": 1, "augmentation": 0, "sources": [
        {"kind": "folder", "root": str(small)},
        {"kind": "folder", "root": str(big), "rescale": {"reference": "source:0"}},
    ]})
    from qdgset.pipeline.registration import apply_rescaling, enumerate_objects

    entries = apply_rescaling(cfg, enumerate_objects(cfg))
    b = next(e for e in entries if e.name == "b")
    assert b.extra["rescale_factor"] == pytest.approx(np.linalg.norm([0.03, 0.04, 0.05]) / np.linalg.norm([0.5] * 3))
    assert "rescale_factor" not in next(e for e in entries if e.name == "s").extra


def test_a_stuck_object_times_out_is_recorded_and_the_run_goes_on(tmp_path, boxes, monkeypatch):
    import qdgset.pipeline.tasks as tasks

    real = tasks.prepare_for_task

    def stuck(task):
        if task.name == "box_b":
            while True:  # a pathological mesh that never finishes
                time.sleep(0.01)
        return real(task)

    monkeypatch.setattr(tasks, "prepare_for_task", stuck)
    cfg = load_config(write_toml(tmp_path / "job.toml", boxes, k=0, budget=30, batch_size=30,
                                 extra="[limits]\nobject_timeout_s = 4"))
    t0 = time.monotonic()
    s = _gen(cfg, tmp_path / "out")
    assert time.monotonic() - t0 < 120
    from qdgset.dataset.catalog import open_catalog

    with open_catalog(tmp_path / "out") as cat:
        st = {r.name: (r.status, r.error) for r in cat.objects()}
    assert st["box_b"][0] == "failed" and "timed out" in st["box_b"][1] and "object_timeout_s" in st["box_b"][1]
    assert st["box_a"][0] == "done" and st["box_c"][0] == "done"
    assert s["catalog"]["failed"] == 1


@pytest.mark.slow  # worker processes or a subprocess run: seconds each; CI runs it
def test_a_worker_stuck_in_native_code_is_killed(tmp_path, boxes, monkeypatch):
    """A task that cannot be interrupted (signals blocked, as in one long C call) is stopped by the
    driver after its time limit and a grace period; its worker is replaced."""
    import qdgset.pipeline.runner as runner
    from qdgset.pipeline.executors import LocalExecutor
    from qdgset.pipeline.tasks import run_object

    from ._stuck import stuck_in_native

    for f in ("box_c.obj",):
        (boxes / f).unlink()
    monkeypatch.setattr(runner, "HARD_TIMEOUT_GRACE_S", 1.0)

    class StuckPool(LocalExecutor):
        def submit(self, fn, arg, key):
            if fn is run_object:
                return super().submit(stuck_in_native, (arg, "box_b"), key)
            return super().submit(fn, arg, key)

    ex = StuckPool(1)
    cfg = load_config(write_toml(tmp_path / "job.toml", boxes, k=0, budget=30, batch_size=30,
                                 extra="[limits]\nobject_timeout_s = 4"))
    try:
        s = _gen(cfg, tmp_path / "out", executor=ex)
    finally:
        ex.close()
    from qdgset.dataset.catalog import open_catalog

    with open_catalog(tmp_path / "out") as cat:
        st = {r.name: (r.status, r.error) for r in cat.objects()}
    assert st["box_b"][0] == "failed" and "worker killed" in st["box_b"][1]
    assert st["box_a"][0] == "done"
    assert s["catalog"] == {"pending": 0, "running": 0, "done": 1, "failed": 1}


def test_quality_trials_relabel_the_archive(tmp_path, boxes):
    for f in ("box_b.obj", "box_c.obj"):
        (boxes / f).unlink()
    # k of k (qdg-shake@3): every elite gets exactly quality_trials re-trials; under a sequential
    # label an elite keeps at least the re-trials its decision took (tests/search/test_loop.py)
    cfg = load_config(write_toml(tmp_path / "job.toml", boxes, k=0, quality_trials=5, budget=300, protocol="qdg-shake@3"))
    _gen(cfg, tmp_path / "out")
    from qdgset.dataset.catalog import open_catalog
    from qdgset.dataset.graspfile import read_grasp_file

    with open_catalog(tmp_path / "out") as cat:
        rec = cat.get("box_a")
        g = read_grasp_file(tmp_path / "out" / rec.grasp_file)
    succ = g.labels["success"].astype(bool)
    assert succ.any()
    q = g.labels["quality"][succ]
    assert np.isfinite(q).all()  # every success-archive elite measured
    assert set(np.asarray(g.labels["dr_trials"])[succ].tolist()) == {5}
    assert set(np.round(q * 5, 6)) <= {0.0, 1.0, 2.0, 3.0, 4.0, 5.0}
    assert g.run["final_dr"] == 5
