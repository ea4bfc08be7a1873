"""``qdgset bench generate``: whole-pipeline throughput on the built-in set and on the YCB objects.

Runs ``qdgset generate`` (fresh dataset folders in a temporary directory, or under ``--keep``) and
prints, per object set: objects finished per hour (core and augmented), core objects per hour,
robust grasps per core-hour (robust grasps / (wall time × workers)), robust grasps per busy
worker-hour, simulated trials per second, and how many transfers reached the threshold.

The YCB set is ``$QDGSET_SHARED/objects/ycb`` (default: the project's ``shared/objects/ycb``;
``--ycb DIR`` to point elsewhere), flat ``*.stl`` files with masses in ``objects.json``; it is
skipped with a message where absent. Its scans are concave: the first run pays for their convex
decompositions (CoACD, cached by mesh content in ``$QDGSET_CACHE``), later runs do not.

Imports of the simulator, meshes and files are made inside the functions that need them: ``qdgset``
imports every ``qdgset.bench`` module when it builds its parser (each registers its ``bench``
section), and the pipeline (MuJoCo, trimesh, h5py) would add seconds to ``qdgset --help``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from qdgset.bench.objects import ycb_dir


def register(sub) -> None:
    p = sub.add_parser("generate", help="objects per hour and robust grasps per core-hour of qdgset generate")
    p.add_argument("--set", choices=["builtin", "ycb", "both"], default="both", help="object set(s) to run (default both)")
    p.add_argument("--budget", type=int, default=None, help="trials per core object (default: the default job's)")
    p.add_argument("--augmentations", type=int, default=None, metavar="K", help="augmentations per core object (default: the default job's)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--ycb", default=None, metavar="DIR", help="YCB folder (default: shared/objects/ycb)")
    p.add_argument("--keep", default=None, metavar="DIR", help="keep the datasets under DIR (default: a temporary folder)")
    p.set_defaults(func=run)


def _ycb_dir(arg: str | None) -> Path:
    return Path(arg) if arg else ycb_dir()


def run(args: argparse.Namespace) -> int:
    from qdgset.pipeline.config import SourceSpec, default_config  # lazy: see the module docstring
    from qdgset.pipeline.runner import generate

    base = default_config()
    base = replace(base, seed=args.seed, report=False)
    if args.budget is not None:
        base = replace(base, budget=args.budget)
    if args.augmentations is not None:
        base = replace(base, augmentations=args.augmentations)
    jobs = []
    if args.set in ("builtin", "both"):
        jobs.append(("builtin (default set)", base))
    if args.set in ("ycb", "both"):
        ydir = _ycb_dir(args.ycb)
        if not any(ydir.glob("*.stl")):
            print(f"ycb: skipped, no YCB meshes at {ydir} (give --ycb DIR or set QDGSET_SHARED)")
        else:
            masses = ydir / "objects.json"
            jobs.append(("ycb", replace(base, sources=(SourceSpec("ycb", root=str(ydir), masses=str(masses) if masses.is_file() else None),))))
    if not jobs:
        return 0
    tmp = None
    root = Path(args.keep) if args.keep else Path(tmp := tempfile.mkdtemp(prefix="qdgset-bench-generate-"))
    print(f"settings: budget {base.budget} trials per core object, K = {base.augmentations}, method {base.method}, "
          f"DR trials {base.dr_trials}, workers {args.workers}, cpus {os.cpu_count()}")
    try:
        for label, cfg in jobs:
            out = root / label.split()[0]
            if out.exists() and not args.keep:
                raise SystemExit(f"{out} exists")
            t0 = time.perf_counter()
            s = generate(cfg, out, workers=args.workers, progress=True, quiet=False, report=False)
            wall = time.perf_counter() - t0
            _print(label, s, wall, args.workers)
    finally:
        if tmp is not None:
            import shutil

            shutil.rmtree(tmp, ignore_errors=True)
    return 0


def _print(label: str, s: dict, wall: float, workers: int) -> None:
    run_, ds, tr = s["this_run"], s["dataset"], s["transfer"]
    n = run_["objects_searched"]
    core = ds["core_done"]
    evals = ds["evaluations"]
    print(f"{label}:")
    print(f"  objects        {n} finished ({core} core, {ds['augmented_done']} augmented), "
          f"{s['catalog']['failed']} failed, wall {wall:.1f} s")
    print(f"  objects/hour   {n / wall * 3600:.0f} (core objects/hour {core / wall * 3600:.0f})")
    print(f"  robust grasps  {ds['robust']} ({ds['robust_core']} on core, {ds['robust_augmented']} on augmented objects)")
    print(f"  robust grasps per core-hour  {ds['robust'] / (wall * workers) * 3600:.0f}"
          f"  (per busy worker-hour {run_['robust_per_busy_hour']:.0f})")
    print(f"  trials         {evals} simulated ({ds['evaluations_core']} core, {ds['evaluations_augmented']} transfer), "
          f"{evals / wall:.0f}/s wall")
    if tr["augmented"]:
        print(f"  transfer       {tr['successful']}/{tr['augmented']} reached {tr['threshold']} grasps; "
              f"mean carry-over rate {tr['mean_rate']:.2f}")
