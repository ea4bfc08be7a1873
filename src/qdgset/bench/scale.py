"""``qdgset bench scale``: the dataset commands on a synthetic dataset of N objects (docs/scale.md).

Builds the dataset by replicating a real one (``--from DATASET``; without it, a small built-in
dataset generated first): every done object's grasp file and mesh copied under new names, the
grasp file's ``object/file`` and ``object/name`` rewritten to match, catalog rows inserted through
the catalog's own API; with ``--grasps-per-object K`` each source object's grasps are first repeated
to K rows. Then runs each command in a child process (``info``, ``subset`` keeping half by size,
``merge`` of the two halves, ``export`` to zarr and to ACRONYM, ``report``, the batch iterator and
``load_dataset_arrays``) and prints its wall time, peak memory and grasps per second; and measures
what reading one grasp file costs (a one-grasp file: the fixed cost; a K-grasp file: fixed cost
plus its data).

Peak memory, two ways: the largest process's peak RSS (``wait4``'s ``ru_maxrss``: the command's
main process) and the peak of the sum of RSS over the command's process tree (main process,
forkserver and workers), sampled from ``/proc`` every 0.1 s (Linux; "n/a" elsewhere). CPU seconds:
the main process's (``wait4``) plus each worker's last sampled figure.

Outputs of each command are deleted after it ran (disk); ``--work DIR`` keeps the synthetic
dataset for the next run (rebuilt only when its object count differs). ``--json FILE`` writes
the figures.

Imports of the dataset layer and h5py are made inside the functions: ``qdgset`` imports every
bench module to build its parser.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

COMMANDS = ("info", "subset", "merge", "export-zarr", "export-acronym", "report", "iterator", "load")
#: QDGset's size (the issue's targets are stated there): objects, and grasps per object on average.
TARGET_OBJECTS = 40_000


def register(sub) -> None:
    p = sub.add_parser("scale", help="wall time, peak memory and grasps/s of the dataset commands at N objects")
    p.add_argument("--from", dest="source", type=Path, default=None, metavar="DATASET",
                   help="dataset to replicate (default: generate a small built-in one first)")
    p.add_argument("--objects", type=int, default=1200, metavar="N", help="objects of the synthetic dataset (default 1200)")
    p.add_argument("--grasps-per-object", type=int, default=None, metavar="K",
                   help="repeat each source object's grasps to K rows first (QDGset: ~1,550 per object)")
    p.add_argument("--commands", default=",".join(COMMANDS), help=f"comma-separated, of {', '.join(COMMANDS)}")
    p.add_argument("--workers", type=int, default=None, metavar="W", help="--workers of the commands (default theirs)")
    p.add_argument("--work", type=Path, default=None, metavar="DIR",
                   help="folder for the synthetic dataset, kept for the next run (default: a temporary folder)")
    p.add_argument("--batch", type=int, default=4096, help="batch size of the iterator (default 4096)")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the figures as JSON")
    p.set_defaults(func=run)


# --------------------------------------------------------------------------------------------
# the synthetic dataset
# --------------------------------------------------------------------------------------------
def _small_source(work: Path) -> Path:
    """A small real dataset of the built-in objects (one core worker, a small budget, no views)."""
    from dataclasses import replace

    from qdgset.pipeline.config import default_config  # lazy: see the module docstring
    from qdgset.pipeline.runner import generate

    out = work / "source"
    if not (out / "catalog.sqlite").exists():
        cfg = replace(default_config(), budget=400, augmentations=1, report=False, observations=None)
        print(f"bench scale: generating a small built-in source dataset in {out} ...", flush=True)
        generate(cfg, out, workers=1, progress=False, quiet=True, report=False)
    return out


def _templates(source: Path, work: Path, k: int | None) -> list[dict[str, Any]]:
    """Per done source object: its catalog row, grasp file (repeated to ``k`` rows) and summary."""
    import numpy as np

    from qdgset.dataset.catalog import open_catalog  # lazy: see the module docstring
    from qdgset.dataset.graspfile import GraspSet, read_grasp_file, write_grasp_file
    from qdgset.dataset.summary import summary_json

    out = []
    tdir = work / "templates"
    tdir.mkdir(parents=True, exist_ok=True)
    with open_catalog(source) as cat:
        for rec in cat.objects(status="done"):
            g = read_grasp_file(cat.absolute(rec.grasp_file))
            if k is not None and len(g):
                g = GraspSet.concatenate([g] * math.ceil(k / len(g)), run=g.run).select(np.arange(k))
            path = write_grasp_file(tdir / f"{rec.name}.h5", g)
            c = g.counts()
            out.append({"rec": rec, "grasp": path.read_bytes(), "mesh": cat.absolute(rec.mesh_file).read_bytes(),
                        "suffix": Path(rec.mesh_file).suffix, "counts": c, "summary": summary_json(g)})
    if not out:
        raise SystemExit(f"bench scale: {source} has no done object to replicate")
    return out


def _replica(t: dict[str, Any], i: int, block: int, root: Path) -> dict[str, Any]:
    """Write one replica's files; return its catalog row."""
    import h5py

    from qdgset.dataset.graspfile import file_sha256  # lazy: see the module docstring

    rec = t["rec"]
    name = f"{rec.name}_r{block:05d}"
    mesh_rel, grasp_rel = f"meshes/{name}{t['suffix']}", f"grasps/{name}.h5"
    (root / mesh_rel).write_bytes(t["mesh"])
    gp = root / grasp_rel
    gp.write_bytes(t["grasp"])
    with h5py.File(gp, "r+") as f:  # the copy names its own mesh and object
        f["object/file"][()] = f"../{mesh_rel}"
        if "object/name" in f:
            f["object/name"][()] = name
    row = rec.as_dict()
    row.update(name=name, mesh_file=mesh_rel, grasp_file=grasp_rel, grasp_sha256=file_sha256(gp),
               core_object=f"{rec.core_object}_r{block:05d}" if rec.core_object else None,
               views_file=None, views=None, views_sha256=None, summary_json=t["summary"],
               grasps=t["counts"]["grasps"], successes=t["counts"]["successes"], robust=t["counts"]["robust"])
    return row


def build(source: Path, root: Path, n: int, k: int | None, work: Path) -> dict[str, Any]:
    """The synthetic dataset of ``n`` objects at ``root`` (reused when it holds ``n`` already)."""
    from qdgset.dataset.catalog import create_catalog, open_catalog  # lazy: see the module docstring

    if (root / "catalog.sqlite").exists():
        with open_catalog(root) as cat:
            if len(cat) == n:
                return cat.totals()
        shutil.rmtree(root)
    templates = _templates(source, work, k)
    (root / "meshes").mkdir(parents=True)
    (root / "grasps").mkdir()
    t0 = time.perf_counter()
    with create_catalog(root) as cat:
        rows = []
        for i in range(n):
            rows.append(_replica(templates[i % len(templates)], i, i // len(templates), root))
            if len(rows) == 500 or i == n - 1:
                cat.insert_records(rows)
                rows = []
                print(f"\rbench scale: built {i + 1:,}/{n:,} objects", end="", file=sys.stderr, flush=True)
        print(f" ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
        cat.set_meta("generated_by", json.dumps({"bench scale": {"from": str(source), "objects": n, "k": k}}))
        return cat.totals()


# --------------------------------------------------------------------------------------------
# measuring a child process
# --------------------------------------------------------------------------------------------
def _tree(pid: int) -> list[int]:
    """``pid`` and its descendants (Linux /proc; [] where unavailable)."""
    out, todo = [], [pid]
    try:
        while todo:
            p = todo.pop()
            out.append(p)
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as fh:
                    todo.extend(int(x) for x in fh.read().split())
    except (OSError, ValueError):
        pass
    return out


def _proc(pid: int) -> tuple[int, float] | None:
    """(RSS in bytes, user + system CPU seconds) of one process, None once it is gone."""
    try:
        with open(f"/proc/{pid}/statm") as fh:
            rss = int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return rss, (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


#: A tiny launcher between the bench and the command: a process forked from the bench would start
#: with the bench's own RSS high-water mark, so the command is forked from this small one instead,
#: which reports the command's peak RSS (``wait4``: the command and the workers it waited for).
_LAUNCH = ("import os, sys\npid = os.fork()\nif pid == 0:\n    os.execvp(sys.argv[1], sys.argv[1:])\n"
           "_, st, ru = os.wait4(pid, 0)\nprint('QDGSET_MAXRSS', ru.ru_maxrss, ru.ru_utime + ru.ru_stime, flush=True)\n"
           "sys.exit(os.waitstatus_to_exitcode(st))")


def measure(cmd: list[str]) -> dict[str, Any]:
    """Run ``cmd``; its wall time (s), exit status, peak RSS of its largest process and of its tree."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-S", "-c", _LAUNCH, *cmd], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=dict(os.environ, QDGSET_PROGRESS_INTERVAL="30"))
    peak: dict[str, Any] = {"tree": None, "cpu": {}}
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(0.1):
            pids = _tree(proc.pid)
            stats = {p: v for p in pids[2:] if (v := _proc(p)) is not None}  # not the launcher nor the command
            if pids and (total := sum(v[0] for p in pids if (v := _proc(p)) is not None)):
                peak["tree"] = max(peak["tree"] or 0, total)
            for p, (_, cpu) in stats.items():  # workers: the command never waits for them (forkserver)
                peak["cpu"][p] = max(peak["cpu"].get(p, 0.0), cpu)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    out = proc.stdout.read()
    rc = proc.wait()
    wall = time.perf_counter() - t0
    stop.set()
    th.join()
    maxrss = cpu = None
    for line in out.splitlines()[::-1]:
        if line.startswith("QDGSET_MAXRSS "):
            maxrss = int(line.split()[1]) * (1 if sys.platform == "darwin" else 1024)
            cpu = float(line.split()[2]) + sum(peak["cpu"].values())  # the command's, plus its workers' (sampled)
            break
    return {"wall_s": wall, "cpu_s": cpu, "rc": rc, "peak_rss": maxrss, "peak_tree_rss": peak["tree"],
            "output": out[-2000:]}


# --------------------------------------------------------------------------------------------
# the commands
# --------------------------------------------------------------------------------------------
_ITERATE = ("import sys; from qdgset.dataset import GraspStream\n"
            "n = sum(len(b) for b in GraspStream(sys.argv[1]).batches(int(sys.argv[2])))\nprint('grasps', n)")
_LOAD = ("import sys; from qdgset.dataset import load_dataset_arrays\n"
         "d = load_dataset_arrays(sys.argv[1], max_bytes=None)\nprint('grasps', len(d['transforms']))")


def _median_size(root: Path) -> float:
    import sqlite3

    con = sqlite3.connect(root / "catalog.sqlite")
    sizes = sorted(r[0] for r in con.execute("SELECT size FROM objects WHERE size IS NOT NULL"))
    con.close()
    return sizes[len(sizes) // 2] if sizes else 1.0


def _plan(ds: Path, work: Path, names: list[str], workers: int | None, batch: int) -> list[tuple]:
    """(name, command, grasps it processes or None, outputs to delete) for each command asked for."""
    q = [sys.executable, "-m", "qdgset"]
    w = ["--workers", str(workers)] if workers else []
    half = repr(_median_size(ds))
    plan = {
        "info": (q + ["info", str(ds)], None, []),
        "subset": (q + ["subset", str(ds), "--out", str(work / "A"), "--max-size", half] + w, "A", []),
        "merge": (q + ["merge", str(work / "A"), str(work / "B"), "--out", str(work / "M")] + w, "M", ["M"]),
        "export-zarr": (q + ["export", str(ds), "--format", "zarr", "--out", str(work / "XZ")] + w, "ds", ["XZ"]),
        "export-acronym": (q + ["export", str(ds), "--format", "acronym", "--out", str(work / "XA")] + w, "ds", ["XA"]),
        "report": (q + ["report", str(ds), "--out", str(work / "R"), "--quiet"], "ds", ["R"]),
        "iterator": ([sys.executable, "-c", _ITERATE, str(ds), str(batch)], "ds", []),
        "load": ([sys.executable, "-c", _LOAD, str(ds)], "ds", []),
    }
    return [(n, *plan[n]) for n in names]


def _grasps_of(root: Path) -> int | None:
    import sqlite3

    if not (root / "catalog.sqlite").exists():
        return None
    con = sqlite3.connect(root / "catalog.sqlite")
    n = con.execute("SELECT COALESCE(SUM(grasps), 0) FROM objects WHERE status='done'").fetchone()[0]
    con.close()
    return int(n)


def _run_commands(ds: Path, work: Path, names: list[str], workers: int | None, batch: int) -> list[dict[str, Any]]:
    rows = []
    if "merge" in names:  # the second half, for the merge (not timed)
        q = [sys.executable, "-m", "qdgset", "subset", str(ds), "--out", str(work / "B"),
             "--min-size", repr(_median_size(ds) * (1 + 1e-12))]
        subprocess.run(q + (["--workers", str(workers)] if workers else []), check=True, capture_output=True)
        if "subset" not in names:
            subprocess.run([sys.executable, "-m", "qdgset", "subset", str(ds), "--out", str(work / "A"), "--max-size",
                            repr(_median_size(ds))], check=True, capture_output=True)
    for name, cmd, counted, delete in _plan(ds, work, names, workers, batch):
        print(f"bench scale: {name} ...", file=sys.stderr, flush=True)
        r = measure(cmd)
        grasps = _grasps_of(work / counted) if counted in ("A", "M") else (_grasps_of(ds) if counted else None)
        r.update(command=name, grasps=grasps, grasps_per_s=grasps / r["wall_s"] if grasps else None,
                 grasps_per_cpu_s=grasps / r["cpu_s"] if grasps and r["cpu_s"] else None)
        rows.append(r)
        if r["rc"] != 0:
            print(f"bench scale: {name} failed ({r['rc']}):\n{r['output']}", file=sys.stderr)
        for d in delete:
            shutil.rmtree(work / d, ignore_errors=True)
    for d in ("A", "B"):
        shutil.rmtree(work / d, ignore_errors=True)
    return rows


def read_cost(ds: Path, work: Path, files: int = 200) -> dict[str, float]:
    """Seconds per read_grasp_file of a one-grasp file (the fixed cost) and of the dataset's own files."""
    from qdgset.dataset.graspfile import read_grasp_file, write_grasp_file  # lazy: see the module docstring

    paths = sorted((ds / "grasps").glob("*.h5"))[:files]
    one = work / "one-grasp"
    one.mkdir(exist_ok=True)
    small = []
    for p in paths[:20]:
        small.append(write_grasp_file(one / p.name, read_grasp_file(p).select([0])))

    def per_file(ps: list[Path], repeat: int = 3) -> float:
        best = math.inf
        for _ in range(repeat):
            t0 = time.thread_time()
            for p in ps:
                read_grasp_file(p)
            best = min(best, (time.thread_time() - t0) / len(ps))
        return best

    fixed, full = per_file(small * 5), per_file(paths)
    shutil.rmtree(one, ignore_errors=True)
    n = sum(len(read_grasp_file(p)) for p in paths) / len(paths)
    return {"fixed_s": fixed, "full_s": full, "grasps_per_file": n, "data_s": full - fixed}


# --------------------------------------------------------------------------------------------
# the command
# --------------------------------------------------------------------------------------------
def _mb(v: float | None) -> str:
    return "n/a" if v is None else f"{v / 1e6:,.0f} MB"


def _print(rows: list[dict[str, Any]], read: dict[str, float] | None, totals: dict[str, int], n: int) -> None:
    f = TARGET_OBJECTS / n
    print(f"synthetic dataset: {totals['objects']:,} objects, {totals['grasps']:,} grasps "
          f"({totals['grasps'] / max(1, totals['objects']):,.0f} per object); cpus {os.cpu_count()}, "
          f"load average {os.getloadavg()[0]:.1f}" if hasattr(os, "getloadavg") else "")
    print(f"{'command':15s} {'wall':>8s} {'CPU':>8s} {'peak (largest)':>15s} {'peak (tree)':>12s} {'grasps/s':>10s} "
          f"{'grasps/CPU-s':>13s} {'wall x' + format(f, '.3g'):>10s}")
    for r in rows:
        gs = f"{r['grasps_per_s']:,.0f}" if r["grasps_per_s"] else "-"
        gc = f"{r['grasps_per_cpu_s']:,.0f}" if r.get("grasps_per_cpu_s") else "-"
        cpu = f"{r['cpu_s']:.1f}s" if r.get("cpu_s") is not None else "n/a"
        status = "" if r["rc"] == 0 else f"  FAILED ({r['rc']})"
        print(f"{r['command']:15s} {r['wall_s']:7.1f}s {cpu:>8s} {_mb(r['peak_rss']):>15s} {_mb(r['peak_tree_rss']):>12s} "
              f"{gs:>10s} {gc:>13s} {r['wall_s'] * f:9.0f}s{status}")
    print(f"(last column: the wall time scaled by {TARGET_OBJECTS:,} / {n:,} objects; CPU: user + system of the "
          "command and its workers)")
    if read:
        print(f"read_grasp_file: {read['fixed_s'] * 1e3:.2f} ms per file of one grasp (the fixed cost), "
              f"{read['full_s'] * 1e3:.2f} ms per file of {read['grasps_per_file']:,.0f} grasps "
              f"(data: {read['data_s'] * 1e3:.2f} ms; CPU time of this process)")


def run(args: argparse.Namespace) -> int:
    names = [c.strip() for c in args.commands.split(",") if c.strip()]
    bad = [c for c in names if c not in COMMANDS + ("read",)]
    names = [c for c in COMMANDS + ("read",) if c in names]  # subset makes the half that merge reads
    if bad:
        raise SystemExit(f"bench scale: unknown command {bad[0]!r}; choose among {', '.join(COMMANDS)}, read")
    if args.objects < 1:
        raise SystemExit("bench scale: --objects must be at least 1")
    tmp = None
    work = args.work if args.work is not None else Path(tmp := tempfile.mkdtemp(prefix="qdgset-bench-scale-"))
    try:
        work.mkdir(parents=True, exist_ok=True)
        source = args.source if args.source is not None else _small_source(work)
        ds = work / f"synthetic-{args.objects}"
        totals = build(source, ds, args.objects, args.grasps_per_object, work)
        rows = _run_commands(ds, work, [c for c in names if c != "read"], args.workers, args.batch)
        read = read_cost(ds, work) if "read" in names or args.commands == ",".join(COMMANDS) else None
        _print(rows, read, totals, args.objects)
        if args.json:
            data = {"objects": args.objects, "totals": totals, "source": str(source), "workers": args.workers,
                    "cpus": os.cpu_count(), "commands": [{k: v for k, v in r.items() if k != "output"} for r in rows],
                    "read_grasp_file": read}
            args.json.write_text(json.dumps(data, indent=1))
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0
