from __future__ import annotations

import sqlite3
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from qdgset.dataset.catalog import (
    SCHEMA_VERSION,
    create_catalog,
    open_catalog,
)
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.folder import Dataset
from qdgset.dataset.loaders import load_dataset_arrays, load_dataset_grasps

from ._helpers import make_dataset, make_grasps, write_box


def test_add_claim_done_failed(tmp_path):
    with create_catalog(tmp_path) as cat:
        assert cat.get_meta("schema_version") == str(SCHEMA_VERSION)
        a = cat.add_object("core1", "meshes/core1.obj", "aa", source="ycb", size=0.1, budget=1000)
        assert a.status == "pending" and a.attempts == 0 and not a.is_augmented
        again = cat.add_object("core1", "meshes/core1.obj", "aa", source="ycb")
        assert again.id == a.id and len(cat) == 1
        with pytest.raises(DatasetError, match="'core1'.*different mesh"):
            cat.add_object("core1", "meshes/core1.obj", "bb")
        aug = cat.add_object("core1_aug0", "meshes/core1_aug0.obj", "cc", source="ycb", core_object="core1",
                             augmentation_index=0, augmentation=np.diag([0.5, 1, 1.5]))
        np.testing.assert_array_equal(aug.augmentation, np.diag([0.5, 1, 1.5]))
        cat.add_objects([dict(name=f"o{i}", mesh_file=f"meshes/o{i}.obj", mesh_sha256=str(i), source="egad")
                         for i in range(3)])
        # augmented objects wait for their core object with wait_for_core
        got = cat.claim("w1", wait_for_core=True)
        assert got.name == "core1" and got.status == "running" and got.attempts == 1 and got.worker == "w1"
        names = [cat.claim("w1", wait_for_core=True).name for _ in range(3)]
        assert names == ["o0", "o1", "o2"]
        assert cat.claim("w1", wait_for_core=True) is None
        cat.mark_failed("o1", "boom")
        assert cat.get("o1").error == "boom"
        assert cat.count_by_status() == {"pending": 1, "running": 3, "done": 0, "failed": 1}
        assert cat.requeue() == 1 and cat.get("o1").status == "pending"
        assert [r.name for r in cat.objects(kind="augmented")] == ["core1_aug0"]
        assert [r.name for r in cat.objects(source="egad", status="pending")] == ["o1"]
        assert cat.names(kind="core", source=["ycb"]) == ["core1"]
        with pytest.raises(DatasetError, match="unknown status"):
            cat.objects(status="finished")
        with pytest.raises(DatasetError, match="not usable as a file name"):
            cat.add_object("../evil", "x", "y")
        # stale running objects can be reclaimed
        time.sleep(0.01)
        assert cat.claim("w2", reclaim_after_s=3600, names=["o0"]) is None
        assert cat.claim("w2", reclaim_after_s=0.0, names=["o0"]).attempts == 2


def test_dataset_write_and_load(tmp_path):
    root = make_dataset(tmp_path / "ds", names=("box_a", "box_b", "box_a_aug0"))
    with Dataset.open(root) as ds:
        rec = ds.catalog.get("box_a")
        assert rec.status == "done" and rec.grasps == 20 and rec.grasp_file == "grasps/box_a.h5"
        assert rec.mesh_file == "meshes/box_a.obj" and rec.protocol == "qdg-shake@1" and rec.evaluations == 200
        assert rec.size == pytest.approx(np.linalg.norm([0.05, 0.06, 0.08]))
        g = ds.read_grasps("box_a")
        assert g.obj.name == "box_a" and g.obj.sha256 == rec.mesh_sha256 and g.mesh_path() == ds.mesh_path("box_a")
        assert rec.successes == int(g.success.sum()) and rec.robust == int(g.robust.sum())
        assert ds.catalog.get("box_a_aug0").core_object == "box_a"
    sets = load_dataset_grasps(root, verify=True)
    assert list(sets) == ["box_a", "box_b", "box_a_aug0"]
    arr = load_dataset_arrays(root, success_only=True)
    assert arr["transforms"].shape == (sum(int(s.success.sum()) for s in sets.values()), 4, 4)
    assert arr["success"].all() and arr["object_index"].max() == 2 and list(arr["names"]) == list(sets)
    assert load_dataset_arrays(root, kind="core")["object_index"].max() == 1
    # a grasp file changed behind the catalog's back is caught by verify
    p = root / "grasps" / "box_b.h5"
    from qdgset.dataset.graspfile import write_grasp_file

    write_grasp_file(p, make_grasps(3), mesh_path=root / "meshes" / "box_b.obj")
    with pytest.raises(DatasetError, match="box_b.*checksum"):
        load_dataset_grasps(root, verify=True)


def test_mark_done_checks_mesh(tmp_path):
    with Dataset.create(tmp_path / "ds") as ds:
        ds.add_mesh("a", write_box(tmp_path / "a.obj"))
        g = make_grasps(5, mesh_file="../meshes/other.obj")
        from qdgset.dataset.graspfile import write_grasp_file

        write_grasp_file(ds.grasp_path("a"), g)
        with pytest.raises(DatasetError, match="names mesh"):
            ds.catalog.mark_done("a", ds.grasp_path("a"))


def test_not_a_catalog(tmp_path):
    with pytest.raises(DatasetError, match="no such dataset folder"):
        open_catalog(tmp_path / "nope")
    with pytest.raises(DatasetError, match="no catalog"):
        open_catalog(tmp_path)
    (tmp_path / "catalog.sqlite").write_bytes(b"garbage" * 200)
    with pytest.raises(DatasetError, match="not a readable catalog"):
        open_catalog(tmp_path)
    other = tmp_path / "newer"
    with create_catalog(other) as cat:
        cat.set_meta("schema_version", SCHEMA_VERSION + 1)
    with pytest.raises(DatasetError, match="newer than this qdgset"):
        open_catalog(other)


def test_wal_mode(tmp_path):
    create_catalog(tmp_path).close()
    con = sqlite3.connect(tmp_path / "catalog.sqlite")
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    con.close()


def test_two_processes_claiming(tmp_path):
    n = 40
    with create_catalog(tmp_path) as cat:
        cat.add_objects([dict(name=f"o{i:02d}", mesh_file=f"meshes/o{i}.obj", mesh_sha256=str(i)) for i in range(n)])
    script = textwrap.dedent(
        f"""
        import sys
        from qdgset.dataset.catalog import open_catalog
        import time
        cat = open_catalog({str(tmp_path)!r}, busy_timeout_s=30)
        print("ready", flush=True)
        sys.stdin.readline()
        got = []
        while True:
            rec = cat.claim(sys.argv[1])
            if rec is None:
                break
            got.append(rec.name)
            time.sleep(0.005)
            cat.mark_failed(rec.name, "x") if rec.name.endswith("7") else cat.update(rec.name, status="done", grasps=1)
        print(" ".join(got))
        """
    )
    procs = [subprocess.Popen([sys.executable, "-c", script, f"w{i}"], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True) for i in range(2)]
    for p in procs:
        assert p.stdout.readline().strip() == "ready"
    for p in procs:  # start both at once
        p.stdin.write("go\n")
        p.stdin.flush()
    outs = [p.communicate(timeout=120)[0].split() for p in procs]
    assert all(p.returncode == 0 for p in procs)
    a, b = set(outs[0]), set(outs[1])
    assert not (a & b), "an object was claimed twice"
    assert a and b, "both workers should have found work"
    assert a | b == {f"o{i:02d}" for i in range(n)}
    with open_catalog(tmp_path) as cat:
        assert cat.count_by_status() == {"pending": 0, "running": 0, "done": 36, "failed": 4}
        assert all(r.attempts == 1 for r in cat.objects())


def test_relative_dataset_folder_gives_an_absolute_root(tmp_path, monkeypatch):
    """A catalog opened through a relative folder keeps file paths relative to the dataset once."""
    from qdgset.dataset.catalog import create_catalog

    monkeypatch.chdir(tmp_path)
    cat = create_catalog("ds")
    assert cat.root.is_absolute() and cat.root == (tmp_path / "ds")
    assert cat.relative(cat.root / "grasps" / "a.h5") == "grasps/a.h5"
    assert cat.absolute("grasps/a.h5") == tmp_path / "ds" / "grasps" / "a.h5"
