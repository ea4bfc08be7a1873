"""Dataset commands: ``subset``, ``merge``, ``export``, ``import-acronym``, ``info``.

Imports of the dataset layer are made inside the handlers: ``qdgset`` imports every CLI module to
build its parser, and the dataset modules pull in the simulator, trimesh and h5py, which would add
seconds to ``qdgset --help``.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from qdgset.paths import check_output_dir
from qdgset.progress import Progress
from qdgset.sim.protocol import DEFAULT_PROTOCOL


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "subset",
        help="write a filtered copy of a dataset",
        description="Copy the objects of DATASET that pass every filter (with their meshes and grasp files) "
        "to a new dataset folder.",
    )
    p.add_argument("dataset", metavar="DATASET", type=Path)
    p.add_argument("--out", required=True, type=Path, metavar="NEW", help="new dataset folder (absent or empty)")
    p.add_argument("--source", action="append", metavar="S", help="keep objects from this source (repeatable)")
    p.add_argument("--gripper", action="append", metavar="G",
                   help="keep objects searched with this gripper: a name (panda, wsg50) or a spec path as configured (repeatable)")
    p.add_argument("--min-size", type=float, metavar="M", help="minimum bounding-box diagonal (m)")
    p.add_argument("--max-size", type=float, metavar="M", help="maximum bounding-box diagonal (m)")
    p.add_argument("--min-quality", type=float, metavar="Q",
                   help="keep only grasps whose DR quality is at least Q (unmeasured quality fails); "
                   "objects left without grasps are left out")
    kind = p.add_mutually_exclusive_group()
    kind.add_argument("--core-only", action="store_true", help="only core (not augmented) objects")
    kind.add_argument("--augmented-only", action="store_true", help="only augmented objects")
    p.add_argument("--status", default="done", metavar="S",
                   help="catalog statuses to keep, comma-separated, or 'any' (default: done)")
    p.add_argument("--no-verify", action="store_true", help="skip checksum verification of the source files")
    _workers_option(p)
    p.set_defaults(func=cmd_subset)
    _register_merge_export(subparsers)
    _register_import_info(subparsers)


def _register_merge_export(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "merge",
        help="merge datasets into a new one",
        description="Merge datasets made by different people. Every grasp file is validated and every checksum "
        "and provenance record (code version, protocol) verified first; conflicting objects (same name with a "
        "different mesh or protocol) are refused by name.",
    )
    p.add_argument("datasets", nargs="+", metavar="DATASET", type=Path)
    p.add_argument("--out", required=True, type=Path, metavar="M")
    p.add_argument("--on-duplicate", choices=("error", "first", "concat"), default="error",
                   help="an object done in several datasets with different grasp files: refuse (default), keep "
                   "the first dataset's, or stack the grasps")
    p.add_argument("--allow-mixed-protocols", action="store_true",
                   help="merge datasets labelled under different protocols (per object they must still agree)")
    _workers_option(p)
    p.set_defaults(func=cmd_merge)

    p = subparsers.add_parser(
        "export",
        help="export a dataset as ACRONYM h5, JSON, Zarr or DexGraspBench grasps",
        description="Export the done objects of DATASET. acronym: OUT/grasps/<name>.h5 with ACRONYM's keys "
        "(mesh root: OUT); json: OUT/<name>.json; zarr: OUT/grasps.zarr with flat arrays (needs zarr).",
    )
    p.add_argument("dataset", metavar="DATASET", type=Path)
    p.add_argument("--format", required=True, choices=("acronym", "json", "zarr", "dexgraspbench"), dest="fmt",
                   help="dexgraspbench: a hand's grasps as DexGraspBench reads them (DATASET may be one grasp file; "
                   "docs/file-format.md)")
    p.add_argument("--out", required=True, type=Path, metavar="DIR")
    p.add_argument("--success-only", action="store_true", help="export only the success archive (success = 1)")
    _workers_option(p)
    p.set_defaults(func=cmd_export)


def _register_import_info(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "import-acronym",
        help="import ACRONYM grasp files into a dataset",
        description="Read ACRONYM-style grasp files (grasps/transforms, grasps/qualities/flex/object_in_gripper, "
        "object/file, object/scale, object/mass) into a qdgset dataset. The original labels are kept as "
        "grasps/qualities/acronym/object_in_gripper; without --relabel, qdgset's labels are derived from them "
        "(protocol 'acronym-flex').",
    )
    p.add_argument("files", nargs="+", metavar="FILE", type=Path)
    p.add_argument("--out", required=True, type=Path, metavar="DATASET", help="dataset folder (created or extended)")
    p.add_argument("--mesh-root", type=Path, metavar="DIR",
                   help="folder that object/file is relative to (default: beside the file, then its parent)")
    p.add_argument("--source", default="acronym", help="source name recorded in the catalog (default: acronym)")
    p.add_argument("--relabel", action="store_true", help="re-label every grasp with qdgset's MuJoCo trial")
    p.add_argument("--protocol", default=DEFAULT_PROTOCOL, help=f"trial protocol for --relabel (default: {DEFAULT_PROTOCOL})")
    p.add_argument("--dr", type=int, metavar="N", help="randomised re-trials per success for --relabel")
    p.add_argument("--seed", type=int, default=0, help="seed of the randomised re-trials (default: 0)")
    p.add_argument("--threads", type=int, default=1, help="simulation threads for --relabel")
    p.add_argument("--keep-going", action="store_true", help="record failing files as failed and go on")
    _workers_option(p, note=" (without --relabel; --relabel simulates in this process, with --threads)")
    p.set_defaults(func=cmd_import_acronym)

    p = subparsers.add_parser("info", help="summarise a dataset or one grasp file",
                              description="Objects by status and source, grasp counts; or the counts of one grasp file (.h5).")
    p.add_argument("dataset", metavar="DATASET", type=Path, help="dataset folder, or a grasp file (.h5)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_info)


def _workers_option(p: argparse.ArgumentParser, note: str = "") -> None:
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="processes for checksums, copies and per-object conversion (default: one per CPU where "
                   f"there are at least 32 objects per CPU, else 1; the output is the same whatever N){note}")


def _print_report(rep: Any) -> None:
    for line in rep.lines():
        print(line)


@contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM (``kill``, ``timeout``, a batch scheduler) stops the command like Ctrl-C: the partial
    output is removed before it exits (docs/scale.md)."""

    def stop(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    try:
        old = signal.signal(signal.SIGTERM, stop)
    except ValueError:  # not the main thread: leave the signal alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@contextmanager
def _object_progress(command: str, total: int = 0) -> Iterator[Callable[[int, int, int], None]]:
    """The project's progress line for a per-object command: objects done/total, grasps, grasps/s, ETA."""
    prog = Progress(f"qdgset {command}", total=total or None, unit="objects")
    t0 = time.monotonic()

    def update(done: int, total: int, grasps: int) -> None:
        dt = time.monotonic() - t0
        prog.update(completed=done, total=total, grasps=int(grasps), **{"grasps/s": grasps / dt if dt > 0 else None})

    with _terminate_as_interrupt(), prog:
        yield update


def cmd_subset(args: argparse.Namespace) -> int:
    from qdgset.dataset.ops import subset_dataset  # lazy: see the module docstring

    check_output_dir(args.out, create=False)
    statuses = None if args.status.strip() == "any" else [s.strip() for s in args.status.split(",") if s.strip()]
    kind = "core" if args.core_only else "augmented" if args.augmented_only else None
    with _object_progress("subset") as progress:
        rep = subset_dataset(
            args.dataset, args.out, sources=args.source, min_size=args.min_size, max_size=args.max_size,
            grippers=args.gripper, min_quality=args.min_quality, kind=kind, statuses=statuses,
            verify=not args.no_verify, workers=args.workers, progress=progress,
        )
    _print_report(rep)
    if rep.objects == 0:
        print(f"qdgset subset: warning: no object of {args.dataset} passed the filters; {args.out} holds none",
              file=sys.stderr)
    return 0


def cmd_merge(args: argparse.Namespace) -> int:
    from qdgset.dataset.ops import merge_datasets  # lazy: see the module docstring

    check_output_dir(args.out, create=False)

    with _object_progress("merge") as progress:
        rep = merge_datasets(args.datasets, args.out, on_duplicate=args.on_duplicate,
                             allow_mixed_protocols=args.allow_mixed_protocols, workers=args.workers, progress=progress)
    _print_report(rep)
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from qdgset.dataset.export import export_dataset  # lazy: see the module docstring

    check_output_dir(args.out, create=False)

    notes: list[str] = []
    with _object_progress("export") as progress:
        index = export_dataset(args.dataset, args.out, args.fmt, success_only=args.success_only, workers=args.workers,
                               progress=progress, notes=notes)
    for note in notes:
        print(note)
    n = sum(o["grasps"] for o in index["objects"])
    print(f"{args.out}: {len(index['objects'])} objects, {n} grasps ({args.fmt})")
    return 0


def cmd_import_acronym(args: argparse.Namespace) -> int:
    from qdgset.dataset.acronym import import_acronym, sim_relabeler  # lazy: see the module docstring

    check_output_dir(args.out, create=False)
    prog = Progress("qdgset import-acronym", total=len(args.files), unit="files")
    done = {"files": 0, "trials": 0, "file_trials": 0}
    relabel = None
    t0 = time.monotonic()
    if args.relabel:
        def on_chunk(poses_done: int, poses: int, trials: int) -> None:
            done["file_trials"] = trials
            prog.update(poses=f"{poses_done}/{poses}", trials=done["trials"] + trials)

        relabel = sim_relabeler(args.protocol, threads=args.threads, seed=args.seed, dr=args.dr, on_chunk=on_chunk)

    def each(line: str) -> None:  # with --relabel a file takes seconds: one line each
        done["trials"] += done["file_trials"]
        done["file_trials"] = 0
        prog.log(line)

    def counts(files: int, total: int, grasps: int) -> None:
        dt = time.monotonic() - t0
        prog.update(completed=files, total=total, grasps=grasps, trials=done["trials"] if args.relabel else None,
                    **{"grasps/s": grasps / dt if dt > 0 else None})

    with _terminate_as_interrupt(), prog:
        rep = import_acronym(args.files, args.out, mesh_root=args.mesh_root, relabel=relabel,
                             protocol=args.protocol if args.relabel else None, source=args.source,
                             keep_going=args.keep_going, progress=each if args.relabel else None,
                             workers=args.workers, on_progress=counts)
    _print_report(rep)
    return 1 if any(why == "failed" for _, why in rep.skipped) else 0


def dataset_info(dataset: Path) -> dict[str, Any]:
    """The numbers ``qdgset info`` prints."""
    from qdgset.dataset.catalog import open_catalog  # lazy: see the module docstring

    with open_catalog(dataset) as cat:
        rows = cat.summary()
        return {
            "dataset": str(dataset),
            "objects": len(cat),
            "by_status": cat.count_by_status(),
            "rows": rows,
            "grasps": sum(r["grasps"] for r in rows),
            "successes": sum(r["successes"] for r in rows),
            "robust": sum(r["robust"] for r in rows),
            "evaluations": sum(r["evaluations"] for r in rows),
            "protocols": cat.distinct("protocol"),
            "code_versions": cat.distinct("code_version"),
            "failed": [(r.name, r.error) for r in cat.objects(status="failed")][:5],
            "meta": cat.meta(),
        }


def grasp_file_info(path: Path) -> dict[str, Any]:
    """The numbers ``qdgset info FILE.h5`` prints for one grasp file."""
    import numpy as np

    from qdgset.dataset.graspfile import read_grasp_file  # lazy: see the module docstring

    g = read_grasp_file(path)
    q = np.asarray(g.labels["quality"], dtype=float)
    trials = g.labels.get("dr_trials")
    levels = sorted({int(t) for t in np.asarray(trials)[np.isfinite(q)]}) if trials is not None else []
    from qdgset.dataset.runrecord import normalize_run  # lazy: see the module docstring
    from qdgset.sim.label import rule_from_record, stored_estimate  # lazy: see the module docstring

    run = normalize_run(g.run)
    rule = rule_from_record(run.get("robust_label"), run.get("robust_k"))
    est = stored_estimate(g.labels, rule)  # files written before the estimate: from the counts, the file's rule
    fin = np.isfinite(est)
    hist = np.bincount(np.minimum((est[fin] * 10).astype(int), 9), minlength=10).tolist() if fin.any() else [0] * 10
    low = g.labels.get("hold_lower")
    rob = np.asarray(g.labels["robust"], bool)
    return {
        "file": str(path),
        "object": g.obj.name,
        "mesh": str(g.obj.file),
        **g.counts(),
        "quality_measured": int(np.isfinite(q).sum()),
        "quality_retrials": levels,
        "protocol": g.run.get("protocol"),
        "robust_label": rule.id,
        "hold_estimate_deciles": hist,
        "robust_hold_lower_min": float(np.nanmin(np.asarray(low, float)[rob])) if low is not None and rob.any() else None,
        "method": g.run.get("method"),
        "evaluations_total": g.run.get("evaluations_total"),
        "hand": _hand_info(g),
    }


def _hand_info(g) -> dict | None:
    """A hand's file: its type, joints and, per synergy, its grasps, successes and robust grasps."""
    import numpy as np

    if g.hand is None:
        return None
    syn = np.asarray(g.hand["synergy"], int)
    by = {name: [int((syn == k).sum()), int(g.success[syn == k].sum()), int(g.robust[syn == k].sum())]
          for k, name in enumerate(g.hand["synergy_names"])}
    return {"type": g.gripper_type, "joints": len(g.hand["joint_names"]), "by_synergy": by}


def cmd_info(args: argparse.Namespace) -> int:
    if args.dataset.is_file() and args.dataset.suffix.lower() in (".h5", ".hdf5"):
        gi = grasp_file_info(args.dataset)
        if args.json:
            print(json.dumps(gi, indent=1, default=str))
            return 0
        retr = ", ".join(map(str, gi["quality_retrials"])) or "none"
        print(
            f"{gi['file']}: grasp file of {gi['object'] or '?'} ({gi['mesh']}): {gi['grasps']} grasps, "
            f"{gi['valid']} valid, {gi['successes']} successes, {gi['robust']} robust; quality measured for "
            f"{gi['quality_measured']} (re-trials per grasp: {retr}); protocol {gi['protocol']}, method {gi['method']}, "
            f"{gi['evaluations_total']} simulated trials"
        )
        print(f"robust label: {gi['robust_label']}")
        if gi["hand"] is not None:
            hi = gi["hand"]
            print(f"hand {hi['type']}: {hi['joints']} joints; by synergy (grasps / successes / robust): "
                  + ", ".join(f"{k} {a}/{b}/{c}" for k, (a, b, c) in hi["by_synergy"].items()))
        h = gi["hold_estimate_deciles"]
        if sum(h):
            print("hold estimate of the re-tried grasps, by decile 0.0-0.1 ... 0.9-1.0: " + " ".join(map(str, h)))
        if gi["robust_hold_lower_min"] is not None:
            print(f"lowest lower bound of a robust grasp's hold probability: {gi['robust_hold_lower_min']:.3f}")
        return 0
    info = dataset_info(args.dataset)
    if args.json:
        print(json.dumps(info, indent=1, default=str))
        return 0
    from rich.console import Console
    from rich.table import Table

    console = Console(width=None if sys.stdout.isatty() else 160)
    st = info["by_status"]
    console.print(
        f"[bold]{info['dataset']}[/bold]: {info['objects']} objects "
        f"({', '.join(f'{k} {v}' for k, v in st.items() if v)}), {info['grasps']} grasps, "
        f"{info['successes']} successes, {info['robust']} robust, {info['evaluations']} evaluations"
    )
    table = Table(show_edge=False)
    for col, just in (("source", "left"), ("kind", "left"), ("status", "left"), ("objects", "right"),
                      ("grasps", "right"), ("successes", "right"), ("robust", "right"),
                      ("robust/object", "right"), ("evaluations", "right")):
        table.add_column(col, justify=just)
    for r in info["rows"]:
        per = f"{r['robust'] / r['objects']:.0f}" if r["status"] == "done" and r["objects"] else ""
        table.add_row(r["source"] or "-", r["kind"], r["status"], str(r["objects"]), str(r["grasps"]),
                      str(r["successes"]), str(r["robust"]), per, str(r["evaluations"]))
    console.print(table)
    if info["protocols"]:
        console.print("protocols: " + ", ".join(info["protocols"]))
    if info["code_versions"]:
        console.print("code versions: " + ", ".join(info["code_versions"]))
    for name, err in info["failed"]:
        console.print(f"[red]failed[/red] {name}: {err}")
    return 0
