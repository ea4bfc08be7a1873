"""Streaming subset/merge/export/import-acronym: the same outputs whatever the worker count, and
clean stops (SIGTERM removes the partial output, SIGKILL leaves a hidden one the next run removes)."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from qdgset.dataset.acronym import import_acronym
from qdgset.dataset.catalog import open_catalog
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.export import export_dataset
from qdgset.dataset.ops import merge_datasets, subset_dataset
from qdgset.dataset.parallel import resolve_workers

from ._helpers import make_dataset
from .test_export_import import write_acronym

TIMES = {"id", "created_at", "updated_at", "started_at", "finished_at", "heartbeat_at"}


def tree(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root`` but the catalog (whose timestamps differ), and its rows."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.name.startswith("catalog.sqlite"):
            data = p.read_bytes()
            if p.name == "index.json":  # names the source dataset's folder, which differs here
                data = json.dumps({k: v for k, v in json.loads(data).items() if k != "source"}).encode()
            out[str(p.relative_to(root))] = hashlib.sha256(data).hexdigest()
    if (root / "catalog.sqlite").exists():
        con = sqlite3.connect(root / "catalog.sqlite")
        con.row_factory = sqlite3.Row
        rows = [{k: r[k] for k in r.keys() if k not in TIMES} for r in con.execute("SELECT * FROM objects ORDER BY id")]
        con.close()
        out["catalog rows"] = json.dumps(rows, sort_keys=True)
    return out


def test_resolve_workers():
    assert resolve_workers(None, 3) == 1  # a small job runs in-process
    assert resolve_workers(4, 2) == 2 and resolve_workers(1, 10_000) == 1
    with pytest.raises(DatasetError, match="--workers must be at least 1"):
        resolve_workers(0, 10)


@pytest.mark.slow
def test_outputs_identical_whatever_the_worker_count(tmp_path):
    a = make_dataset(tmp_path / "a", names=("m1", "m2", "m3", "m1_aug0"), seed=0)
    b = make_dataset(tmp_path / "b", names=("m4", "m5"), seed=5)
    c = make_dataset(tmp_path / "c", names=("m1", "m6"), seed=9)  # m1 searched again: stacked by concat
    acr = [write_acronym(tmp_path / "acr", name=f"Box_abc123_{i}", n=10 + i, seed=i)[0] for i in range(3)]
    results = {}
    for w in (1, 2):
        o = tmp_path / f"w{w}"
        subset_dataset(a, o / "sub", min_quality=0.3, workers=w)
        subset_dataset(a, o / "copy", workers=w)
        merge_datasets([a, b, c], o / "merged", on_duplicate="concat", workers=w)
        for fmt in ("acronym", "json", "zarr"):
            export_dataset(o / "merged", o / f"x_{fmt}", fmt, workers=w)
        import_acronym(acr, o / "imp", workers=w)
        results[w] = {k: tree(o / k) for k in ("sub", "copy", "merged", "x_acronym", "x_json", "x_zarr")}
        with open_catalog(o / "imp") as cat:  # elapsed times differ run to run; the rest may not
            results[w]["imp"] = [(r.name, r.grasps, r.robust, r.mesh_sha256, r.summary_json) for r in cat.objects()]
    for key in results[1]:
        assert results[1][key] == results[2][key], key
    assert results[1]["merged"]["catalog rows"].count('"name"') == 7


def _child(script: str, tmp_path: Path) -> subprocess.Popen:
    tests = os.path.dirname(os.path.dirname(__file__))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([tests, os.environ.get("PYTHONPATH", "")]))
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(script)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)


SLOW_MERGE = """
    import sys, time
    from qdgset.dataset import ops
    real = ops._write_object
    calls = []
    def slow(*a, **k):
        out = real(*a, **k)
        calls.append(1)
        if len(calls) == 2:
            print("writing", flush=True)
            time.sleep(60)
        return out
    ops._write_object = slow
    from qdgset.cli import main
    sys.exit(main(["merge", {a!r}, {b!r}, "--out", {out!r}, "--workers", "1"]))
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_killed_merge_leaves_no_output_and_the_next_run_cleans_up(tmp_path, sig):
    a = make_dataset(tmp_path / "a", names=("x1", "x2", "x3"))
    b = make_dataset(tmp_path / "b", names=("y1",), seed=3)
    before = {**tree(a), **{"b/" + k: v for k, v in tree(b).items()}}
    out = tmp_path / "m"
    proc = _child(SLOW_MERGE.format(a=str(a), b=str(b), out=str(out)), tmp_path)
    try:
        assert proc.stdout.readline().strip() == "writing"
        partial = [p for p in tmp_path.iterdir() if p.name.startswith(".m.partial-")]
        assert len(partial) == 1 and (partial[0] / "catalog.sqlite").exists()
        proc.send_signal(sig)
        rc = proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert {**tree(a), **{"b/" + k: v for k, v in tree(b).items()}} == before  # inputs untouched
    assert not out.exists()  # nothing that looks complete
    left = [p for p in tmp_path.iterdir() if p.name.startswith(".m.partial-")]
    if sig == signal.SIGTERM:
        assert rc == 130 and not left  # cleaned up like Ctrl-C
        assert "interrupted" in proc.stderr.read()
    else:
        assert rc == -signal.SIGKILL and len(left) == 1  # hidden, never read as a dataset
        with pytest.raises(DatasetError, match="no such dataset folder"):
            open_catalog(out)
    rep = merge_datasets([a, b], out)  # the next run removes what the killed one left
    assert rep.objects == 4 and not [p for p in tmp_path.iterdir() if p.name.startswith(".m.partial-")]
    assert any("partial output left by a killed run" in n for n in rep.notes) == (sig == signal.SIGKILL)


SLOW_EXPORT = """
    import sys, time
    from qdgset.dataset import export
    real = export._ZarrWriter.add
    def slow(self, res):
        real(self, res)
        if self.k == 2:
            print("writing", flush=True)
            time.sleep(60)
    export._ZarrWriter.add = slow
    from qdgset.cli import main
    sys.exit(main(["export", {ds!r}, "--format", "zarr", "--out", {out!r}, "--workers", "1"]))
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_killed_export_leaves_no_output_and_the_next_run_cleans_up(tmp_path, sig):
    pytest.importorskip("zarr")
    ds = make_dataset(tmp_path / "ds", names=("x1", "x2", "x3"))
    out = tmp_path / "x"
    proc = _child(SLOW_EXPORT.format(ds=str(ds), out=str(out)), tmp_path)
    try:
        assert proc.stdout.readline().strip() == "writing"
        proc.send_signal(sig)
        rc = proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not out.exists()
    left = [p for p in tmp_path.iterdir() if p.name.startswith(".x.partial-")]
    assert (rc, len(left)) == ((130, 0) if sig == signal.SIGTERM else (-signal.SIGKILL, 1))
    notes: list[str] = []
    index = export_dataset(ds, out, "zarr", notes=notes)
    assert len(index["objects"]) == 3 and (out / "index.json").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".x.partial-")]
    assert bool(notes) == (sig == signal.SIGKILL)


def test_a_running_partial_output_is_left_alone(tmp_path):
    """A partial folder whose lock is held belongs to a run still going: not removed."""
    from qdgset.dataset.staging import staged_folder, sweep_partials

    with staged_folder(tmp_path / "o") as tmp:
        assert tmp.name.startswith(".o.partial-") and sweep_partials(tmp_path / "o") == []
        assert tmp.exists()
    assert (tmp_path / "o").is_dir() and not (tmp_path / "o" / ".lock").exists()


def test_import_acronym_resumes_after_a_kill(tmp_path):
    """A killed import leaves finished objects done; the next run imports the rest (and sweeps
    temporary files whose writer is gone)."""
    files = [write_acronym(tmp_path / "acr", name=f"Box_abc123_{i}", seed=i)[0] for i in range(3)]
    import_acronym(files[:2], tmp_path / "ds")
    stale = tmp_path / "ds" / "grasps" / ".Box_abc123_2.h5.999999999.deadbeef.tmp"
    stale.write_bytes(b"half")
    rep = import_acronym(files, tmp_path / "ds")
    assert rep.objects == 1 and len(rep.skipped) == 2 and not stale.exists()
    with open_catalog(tmp_path / "ds") as cat:
        assert cat.count_by_status()["done"] == 3


def test_progress_lines(tmp_path, capsys, monkeypatch):
    """subset, merge, export and import-acronym show the project's progress line (objects, grasps/s, ETA)."""
    from qdgset.cli import main

    monkeypatch.setenv("QDGSET_PROGRESS_INTERVAL", "0.01")
    a = make_dataset(tmp_path / "a", names=("p1", "p2"))
    acr = write_acronym(tmp_path / "acr")[0]
    for argv in (["subset", str(a), "--out", str(tmp_path / "s")], ["merge", str(a), "--out", str(tmp_path / "m")],
                 ["export", str(a), "--format", "json", "--out", str(tmp_path / "x")],
                 ["import-acronym", str(acr), "--out", str(tmp_path / "i")]):
        assert main(argv) == 0
        err = capsys.readouterr().err
        last = [line for line in err.splitlines() if line.startswith(f"qdgset {argv[0]}:")][-1]
        assert "objects" in last or "files" in last
        assert "grasps/s" in last and "ETA" in last and last.endswith("done"), last
