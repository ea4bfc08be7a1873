"""``qdgset bench retest FILE|DATASET``: do the robust labels hold when tried again with fresh seeds?

Every grasp of a grasp file (or of every done object of a dataset) that carries randomised
re-trials is re-tried ``--trials`` times (default 10) with a seed the labels were not made with,
by qdgset's own trial under the file's own protocol, object (mesh, scale, mass, friction; an
augmentation's convex parts as the dataset made them) and gripper. Printed per object and pooled
(docs/protocols.md, "The robust label"):

- **re-test precision**: the share of grasps labelled robust whose fresh hold rate is ≥ ``p0``
  (the label's own p0, 0.8 unless ``--p0``): with 10 re-trials, held in at least 8;
- the mean fresh hold rate of the robust grasps, and the share that held in ≥ 9 of them;
- **re-test-robust voxels**: distinct 1 cm wrist voxels (the file's archive grid) holding a grasp
  labelled robust that also passes the re-test, and the same per 1,000 simulated trials of the
  run that made the file (the search's cost, not the re-test's);
- **calibration**: every re-tried grasp's stored hold estimate (``hold_estimate``; files written
  before it existed: the Jeffreys posterior mean of their ``dr_holds``/``dr_trials``) against its
  fresh hold rate, in deciles of the stored estimate.

This is the corrected metric of the uncertain-QD literature (Flageat & Cully 2024): a label chosen
by a search on its own random re-trials is biased upwards, and only fresh re-trials measure it.
Heavy imports are made inside the functions (``qdgset`` imports every bench module for its parser).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from qdgset.errors import ConfigError

#: The fresh seed unless ``--seed``: one no qdgset command uses by default.
DEFAULT_SEED = 303


def register(sub) -> None:
    p = sub.add_parser("retest", help="re-test labelled grasps with fresh seeds: precision, calibration, re-test-robust voxels")
    p.add_argument("target", help="a grasp file (.h5) or a dataset folder")
    p.add_argument("--trials", type=int, default=10, help="fresh randomised re-trials per grasp (default 10)")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"the fresh seed (default {DEFAULT_SEED}); must differ from the labels' own")
    p.add_argument("--p0", type=float, default=None, help="hold probability a robust grasp must reach (default: the label's p0, 0.8)")
    p.add_argument("--robust-only", action="store_true", help="re-test only the grasps labelled robust (no calibration of the others)")
    p.add_argument("--objects", default=None, help="comma-separated object names of a dataset (default: every done object)")
    p.add_argument("--workers", type=int, default=1, help="processes, one object each at a time (default 1)")
    p.add_argument("--json", default=None, metavar="FILE", help="also write the figures as JSON")
    p.set_defaults(func=run)


def _check_args(args: argparse.Namespace) -> None:
    if args.trials < 1:
        raise ConfigError(f"--trials must be ≥ 1 fresh re-trial, got {args.trials}")
    if args.p0 is not None and not (0.0 < args.p0 < 1.0):
        raise ConfigError(f"--p0 must lie strictly between 0 and 1, got {args.p0}")
    if args.workers < 1:
        raise ConfigError(f"--workers must be ≥ 1, got {args.workers}")


def targets(target: str | os.PathLike, objects: list[str] | None = None) -> list[dict[str, Any]]:
    """What to re-test: one entry per grasp file, ``{"name", "grasp_file", "task"}`` (``task``: the
    dataset's :class:`~qdgset.pipeline.objecttask.ObjectTask`, picklable; None for a lone file)."""
    from qdgset.dataset.catalog import catalog_path, open_catalog  # lazy: see the module docstring
    from qdgset.dataset.errors import DatasetError  # lazy: see the module docstring
    from qdgset.pipeline.objecttask import object_task  # lazy: see the module docstring

    p = Path(target)
    if not p.exists():
        raise ConfigError(f"{p}: no such grasp file or dataset folder")
    if p.is_file():
        return [{"name": p.stem, "grasp_file": str(p), "task": None}]
    if not catalog_path(p).is_file():
        raise ConfigError(f"{p}: a folder without {catalog_path(p).name}: not a dataset")
    out = []
    with open_catalog(p) as cat:
        recs = {r.name: r for r in cat.objects(status="done")}
        names = objects or sorted(recs)
        missing = [n for n in names if n not in recs]
        if missing:
            raise ConfigError(f"{p}: no done object named {missing[0]!r}")
        for n in names:
            rec = recs[n]
            core = recs.get(rec.core_object) if rec.core_object else None
            try:
                task = object_task(rec, p.resolve(), core)
            except ValueError as e:
                raise DatasetError(f"{p}: {e}") from e
            out.append({"name": n, "grasp_file": str(cat.absolute(rec.grasp_file)), "task": task})
    if not out:
        raise ConfigError(f"{p}: no done object to re-test")
    return out


def retest_one(entry: dict[str, Any], trials: int, seed: int, robust_only: bool = False) -> dict[str, Any]:
    """Re-test one grasp file: per re-tested row its stored labels, voxel and fresh holds."""
    # lazy (the module docstring): meshes, the simulator and the files load only for a re-test
    from qdgset.dataset.graspfile import read_grasp_file  # lazy: see the module docstring
    from qdgset.dataset.runrecord import normalize_run  # lazy: see the module docstring
    from qdgset.grippers.retarget import file_gripper  # lazy: see the module docstring
    from qdgset.objects.prepare import prepare_object  # lazy: see the module docstring
    from qdgset.pipeline.tasks import prepare_for_task  # lazy: see the module docstring
    from qdgset.sim.label import rule_from_record, stored_estimate  # lazy: see the module docstring
    from qdgset.dataset.dexgraspbench import hand_from_file  # lazy: see the module docstring
    from qdgset.sim.engines import make_engine, recorded_protocol  # lazy: see the module docstring

    g = read_grasp_file(entry["grasp_file"], genomes=False)
    run = normalize_run(g.run)
    lab = g.labels
    if "robust" not in lab or len(g) == 0:
        raise ConfigError(f"{entry['grasp_file']}: no labelled grasps to re-test")
    if int(run.get("seed", -1)) == int(seed):
        raise ConfigError(f"{entry['grasp_file']}: its labels were made with seed {seed}; a re-test needs a fresh --seed")
    rule = rule_from_record(run.get("robust_label"), run.get("robust_k"))
    robust = np.asarray(lab["robust"], bool)
    retried = np.asarray(lab.get("dr_trials", np.zeros(len(g))), np.int64) > 0
    rows = np.flatnonzero(robust if robust_only else (robust | retried))
    proto = recorded_protocol(run["protocol"], run.get("protocol_settings"))  # a hand's file: its HandProtocol
    gripper = file_gripper(run) if g.hand is None else hand_from_file(g)
    if entry.get("task") is not None:  # a dataset's object: prepared as the dataset prepared it
        obj = prepare_for_task(entry["task"])
    else:
        o = g.obj
        obj = prepare_object(g.mesh_path(), mass=o.mass if np.isfinite(o.mass) else None,
                             friction=o.friction if np.isfinite(o.friction) else 1.0, name=entry["name"])
    ev = make_engine(obj, gripper, proto, robust_k=int(run.get("robust_k") or 3))
    if g.hand is not None:  # each grasp's synergy (and spread) as the file recorded them
        ev.assign_recorded(g.transforms[rows], {k: (v[rows] if isinstance(v, np.ndarray) else v) for k, v in g.hand.items()})
    # the engine slices its re-trials to bound memory (Evaluator.retrials)
    holds = ev.retrials(g.transforms[rows], seed, trials)[0] if len(rows) else np.zeros((0, trials), bool)
    stats = run.get("archive_stats")
    try:
        grid = json.loads(stats) if isinstance(stats, str) else dict(stats or {})
    except ValueError:
        grid = {}
    d = np.asarray(g.descriptors, float)[rows]
    cell = float(grid.get("cell_size", 0.01))
    if {"center", "side"} <= set(grid) and float(grid["side"]) >= cell:
        lower = np.asarray(grid["center"], float) - 0.5 * float(grid["side"])
    else:  # files written before the grid's side was stored as a float (it read 0): the cube's centre
        lower = np.asarray(grid.get("center", np.zeros(3)), float)
    vox = np.floor((d - lower) / cell).astype(np.int64)
    return {
        "name": entry["name"], "rule": rule.id, "p0": float(rule.p0), "protocol": proto.id,
        "evaluations_total": int(run.get("evaluations_total", 0)), "grasps": int(len(g)),
        "robust": robust[rows], "estimate": stored_estimate(lab, rule)[rows],
        "voxel": vox, "fresh": holds.sum(axis=1), "trials": trials,
    }


def _retest_star(a: tuple) -> dict[str, Any]:
    return retest_one(*a)


def summarise(parts: list[dict[str, Any]], p0: float | None = None) -> dict[str, Any]:
    """Per-object and pooled figures of :func:`retest_one` outputs (see the module docstring)."""

    def figures(name: str, robust: np.ndarray, rate: np.ndarray, ok: np.ndarray, voxels: int, evals: int) -> dict[str, Any]:
        n = int(robust.sum())
        return {
            "object": name, "robust": n,
            "precision": float(ok.sum() / n) if n else float("nan"),
            "mean_fresh": float(rate[robust].mean()) if n else float("nan"),
            "at_least_9_of_10": float((rate[robust] >= 0.9 - 1e-12).mean()) if n else float("nan"),
            "retest_robust_voxels": int(voxels), "evaluations_total": int(evals),
            "retest_robust_per_1000": float(1000.0 * voxels / evals) if evals else float("nan"),
        }

    rows, rates, oks = [], [], []
    for part in parts:
        rate = part["fresh"] / part["trials"]
        ok = part["robust"] & (rate >= (part["p0"] if p0 is None else p0) - 1e-12)
        voxels = len(np.unique(part["voxel"][ok], axis=0)) if ok.any() else 0
        rows.append({**figures(part["name"], part["robust"], rate, ok, voxels, part["evaluations_total"]),
                     "rule": part["rule"], "protocol": part["protocol"]})
        rates.append(rate)
        oks.append(ok)
    rate_all = np.concatenate(rates)
    # voxels are an object's own: the pooled count is their sum
    pooled = figures("pooled", np.concatenate([pt["robust"] for pt in parts]), rate_all, np.concatenate(oks),
                     sum(r["retest_robust_voxels"] for r in rows), sum(r["evaluations_total"] for r in rows))
    est = np.concatenate([pt["estimate"] for pt in parts])
    fin = np.isfinite(est)
    dec = np.minimum((est[fin] * 10).astype(int), 9)
    calib = []
    for b in range(10):
        m = dec == b
        if m.any():
            calib.append({"decile": f"{b / 10:.1f}-{(b + 1) / 10:.1f}", "grasps": int(m.sum()),
                          "stored": float(est[fin][m].mean()), "fresh": float(rate_all[fin][m].mean())})
    return {"objects": rows, "pooled": pooled, "calibration": calib}


def run(args: argparse.Namespace) -> int:
    from qdgset.paths import check_output_file  # lazy: see the module docstring

    _check_args(args)
    if args.json:
        check_output_file(args.json)
    entries = targets(args.target, args.objects.split(",") if args.objects else None)
    jobs = [(e, int(args.trials), int(args.seed), bool(args.robust_only)) for e in entries]
    if args.workers > 1 and len(jobs) > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=min(args.workers, len(jobs))) as pool:
            parts = list(pool.map(_retest_star, jobs))
    else:
        parts = [_retest_star(j) for j in jobs]
    out = summarise(parts, args.p0)
    print(f"bench retest: {args.target}, {args.trials} fresh re-trials per grasp, seed {args.seed}")
    print(f"{'object':<28} {'robust':>7} {'precision':>10} {'mean held':>10} {'>=9/10':>7} {'rt-robust voxels':>17} {'per 1k trials':>14}  label")
    for r in out["objects"] + [out["pooled"]]:
        print(f"{r['object']:<28} {r['robust']:>7,} {r['precision']:>10.1%} {r['mean_fresh']:>10.3f} {r['at_least_9_of_10']:>7.1%} "
              f"{r['retest_robust_voxels']:>17,} {r['retest_robust_per_1000']:>14.1f}  {r.get('rule', '')}")
    print("calibration: stored hold estimate against the fresh hold rate, deciles of the stored estimate")
    print(f"{'decile':<9} {'grasps':>7} {'stored':>7} {'fresh':>7} {'diff':>7}")
    for c in out["calibration"]:
        flag = "" if c["grasps"] < 30 else ("  ok" if abs(c["stored"] - c["fresh"]) <= 0.05 else "  off by > 0.05")
        print(f"{c['decile']:<9} {c['grasps']:>7,} {c['stored']:>7.3f} {c['fresh']:>7.3f} {c['fresh'] - c['stored']:>+7.3f}{flag}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"target": str(args.target), "trials": args.trials, "seed": args.seed, **out}, fh, indent=2)
    return 0
