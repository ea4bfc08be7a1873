"""``qdgset generate [CONFIG] --out DATASET [--workers N] [--scheduler tcp://HOST:PORT] [--seed S]``.

Imports of the pipeline and the search are made inside the handlers: ``qdgset`` imports every CLI
module to build its parser, and they pull in the simulator, trimesh, scipy and h5py, which would add
seconds to ``qdgset --help``.
"""

from __future__ import annotations

import argparse

from qdgset.errors import ConfigError
from qdgset.sim.protocol import DEFAULT_PROTOCOL


def register(sub) -> None:
    p = sub.add_parser(
        "generate",
        help="generate (or resume) a whole dataset: search core objects, bootstrap their augmentations",
        description=(
            "Generate a dataset from the sources of CONFIG (TOML or YAML; see qdgset.pipeline.config), or with no "
            "CONFIG the built-in default job (3 procedural shapes and the pybullet mug, 2 augmentations each; a few "
            "minutes on a laptop). Core objects are searched from scratch; each augmentation starts from its core's "
            "grasps carried over, then searches on to its budget (the default transfer; [transfer] variant = "
            "\"paper\" stops after the transfer, docs/method.md). The catalog drives the run: kill it at any moment "
            "and run the same command again to finish it. The same config and seed give the same dataset."
        ),
    )
    p.add_argument("config", nargs="?", metavar="CONFIG", help="job file (.toml, .yaml); default: the built-in job")
    p.add_argument("--out", required=True, metavar="DATASET", help="dataset folder (created; resumed when it exists)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: one per CPU; 0 = run in this process)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the tasks on this Dask distributed scheduler (needs the 'cluster' extra)")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="master seed (overrides the config's)")
    p.add_argument("--budget", type=int, default=None, metavar="N",
                   help="simulated trials per core object (overrides the config's)")
    p.add_argument("--limit", type=int, default=None, metavar="N", help="at most N core objects (overrides the config's)")
    p.add_argument("--augmentations", type=int, default=None, metavar="K", help="augmentations per core object (overrides)")
    p.add_argument("--retry-failed", action="store_true", help="try failed objects again")
    p.add_argument("--no-report", action="store_true", help="do not build the report at the end")
    p.add_argument("--report", action="store_true", help="build the report at the end (the default job always tries)")
    p.add_argument("--quiet", action="store_true", help="no progress display or messages, only the final line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from qdgset.pipeline.config import default_config, load_config, validate  # lazy: see the module docstring
    from qdgset.pipeline.runner import SUMMARY_NAME, generate

    if args.workers is not None and args.scheduler:
        raise ConfigError("give either --workers (local processes) or --scheduler (Dask), not both")
    cfg = load_config(args.config) if args.config else default_config()
    cfg = cfg.with_seed(args.seed)
    changes = {}
    for opt, key, lo in (("budget", "budget", 1), ("limit", "limit", 0), ("augmentations", "augmentations", 0)):
        v = getattr(args, opt)
        if v is not None:
            if v < lo:
                raise ConfigError(f"--{opt} must be >= {lo}, got {v}")
            changes[key] = v
    if changes:
        cfg = replace(cfg, **changes)
        validate(cfg, "command line")
    report = False if args.no_report else (True if args.report else None)
    summary = generate(
        cfg,
        args.out,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.quiet,  # a bar on a terminal, a line every 10 s in a log
        quiet=args.quiet,
        retry_failed=args.retry_failed,
        report=report,
    )
    st = summary["catalog"]
    ds = summary["dataset"]
    run_ = summary["this_run"]
    print(
        f"{args.out}: {st['done']} done ({ds['core_done']} core, {ds['augmented_done']} augmented), "
        f"{st['failed']} failed, {st['pending']} pending; {ds['grasps']:,} grasps, {ds['robust']:,} robust; "
        f"this run {run_['objects_finished']} objects in {summary['wall_s']:.1f} s "
        f"({run_['objects_per_hour']:.0f} objects/h, {run_['robust_per_core_hour']:.0f} robust grasps/core-hour); "
        f"summary: {args.out}/{SUMMARY_NAME}"
    )
    if run_.get("unstable_rollouts"):
        print(f"{run_['unstable_rollouts']} trials went unstable in the simulator (thin or degenerate contacts; "
              "counted as failed; per object in run/search_counters)")
    print(label_note(summary["settings"]))
    tr = summary["transfer"]
    if tr["augmented"]:
        print(f"transfer: {tr['successful']}/{tr['augmented']} augmented objects kept at least {tr['threshold']} "
              f"successful grasps ({tr.get('threshold_rule', 'configured')})")
    return 0


def label_note(settings: dict) -> str:
    """What the counts mean, in the words of this run's settings (docs/protocols.md, "The robust label")."""
    from qdgset.sim.engines import lookup_protocol  # lazy: see the module docstring

    try:
        rule = lookup_protocol(str(settings.get("protocol", DEFAULT_PROTOCOL))).label_rule(int(settings.get("dr_trials", 3)))
    except ConfigError:
        rule = None
    if rule is not None and rule.kind != "k-of-k":
        return (f"labels: robust = survived both shakes and P(hold probability >= {rule.p0:g} | its randomised "
                f"re-trials) >= {rule.confidence:g}, decided by a sequential test (at most {rule.trials_cap} re-trials, "
                f"stopped when decided; each object's own prior, docs/protocols.md); hold_estimate = the posterior "
                f"mean of the hold probability, hold_lower its lower bound; quality = fraction held of the re-trials run "
                f"(dr_trials says how many; NaN where none)")
    k = int(settings.get("dr_trials", 3))
    q = int(settings.get("quality_trials") or 0)
    early = False
    from qdgset.search.methods import get_method  # lazy: see the module docstring

    try:
        early = get_method(str(settings.get("method", "default"))).dr_early_exit
    except ConfigError:  # a method name this release does not know (an old catalog): the plain case
        pass
    if q:
        quality = f"quality = fraction of {q} randomised re-trials held, for every success-archive elite"
    elif early:
        quality = (f"quality = fraction held of the re-trials run, where the search ran them: a grasp's {k} re-trials "
                   f"stop at its first drop (dr_trials says how many ran; NaN where none; set quality_trials = 10 "
                   f"for the protocol's N)")
    else:
        quality = (f"quality = fraction of the {k} randomised re-trials held, where the search ran them "
                   f"(NaN elsewhere; set quality_trials = 10 for the protocol's N)")
    return (f"labels: robust = survived both shakes and held in all {k} randomised re-trials (k of k); {quality}")
