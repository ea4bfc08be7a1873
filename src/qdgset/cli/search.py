"""``qdgset search MESH --out GRASPS.h5``: QD grasp search on one object, written as a grasp file.

The file (layout: :mod:`qdgset.dataset.graspfile`) holds, by default (``--keep archive+negatives``), the success archive (one
elite per 1 cm wrist voxel, every one labelled with its re-trials) plus every simulated
non-success (invalid, missed or one-finger poses) as labelled negatives, ACRONYM-style. Successes
that lost their voxel to a better grasp are left out (``--keep all`` keeps every simulated
sample; their labels are complete only under ``--dr-policy success``). ``run/`` carries the
method, protocol (id and JSON), seed, budget, evaluation counts (``evaluations_total`` = every
simulated trial, re-trials included; ``evaluations_valid_first`` = the reference's count) and
elapsed time.

``--bootstrap GRASPS.h5`` seeds generation 0 with the successes of another grasp file (grasp
transfer): with their genomes when the file has genomes of the method's space
(``--bootstrap-as genomes``, re-decoded on this object), else with their poses in this object's
frame; ``--stop-after-bootstrap`` ends the search right after evaluating them. When MESH is an
augmentation of the object GRASPS.h5 was searched on, ``--augmentation DIR/augmentations.json``
(what ``qdgset augment`` wrote) carries the grasps over as ``qdgset generate`` does, with the
transfer variant ``--transfer`` (:mod:`qdgset.pipeline.bootstrap`; default: generate's): the
search then stops after the transfer or goes on until ``--budget`` as the variant says
(``--stop-after-bootstrap`` stops it in any case), and ``run/transfer`` records where the
transferred trials went.

Imports of the simulator, the search and files are made inside the handlers: ``qdgset`` imports
every CLI module to build its parser, and MuJoCo, trimesh and h5py would add seconds to
``qdgset --help``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from qdgset.cli.evaluate import add_gripper_option, add_label_options, print_unstable
from qdgset.errors import ConfigError
from qdgset.grippers.hand import load_any_gripper
from qdgset.grippers.load import load_gripper  # already loaded by qdgset.cli.evaluate
from qdgset.paths import check_output_file
from qdgset.progress import Progress
from qdgset.sim.protocol import DEFAULT_PROTOCOL

KEEP = ("archive+negatives", "archive", "all")


def register(sub: argparse._SubParsersAction) -> None:
    from qdgset.search.methods import DEFAULT_METHOD, METHODS  # lazy: see the module docstring

    p = sub.add_parser(
        "search",
        help="Quality-Diversity grasp search on one mesh; writes a grasp file",
        description="Search 6-DoF Panda grasps on one object with QDG-6DoF-style Quality-Diversity (or a baseline sampler).",
    )
    p.add_argument("mesh", help="object mesh (any format trimesh reads), metres, object frame")
    p.add_argument("--mass", type=float, default=None, help="object mass in kg (default: density × volume)")
    p.add_argument("--density", type=float, default=None, help="density in kg/m³ when no mass is given")
    p.add_argument("--friction", type=float, default=1.0, help="object friction coefficient (default 1.0)")
    p.add_argument("--method", default=DEFAULT_METHOD, help=f"search method (default {DEFAULT_METHOD}); one of: {', '.join(METHODS)}")
    p.add_argument("--budget", type=int, default=20_000, help="simulated trials, re-trials included (default 20000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the search and of the randomised re-trials")
    p.add_argument("--robust-k", type=int, default=3, help="k of the k-of-k robust label of protocols @1-@3 (default 3); "
                   "the sequential label of @4 takes --p0 and --confidence instead")
    p.add_argument("--dr", type=int, default=0, help="re-trials for the final quality label of every success-archive elite (0 = keep the search's k; e.g. 10)")
    p.add_argument("--dr-policy", choices=["success", "fit2", "lazy"], default=None, help="which successes get re-trials during the search (default: the method's)")
    p.add_argument("--protocol", default=DEFAULT_PROTOCOL, help=f"trial protocol (default {DEFAULT_PROTOCOL})")
    p.add_argument("--threads", type=int, default=1, help="simulation threads (default 1)")
    p.add_argument("--batch", type=int, default=500, help="offspring per generation (default 500)")
    p.add_argument("--keep", choices=KEEP, default="archive+negatives", help="rows written (default archive+negatives)")
    p.add_argument("--bootstrap", default=None, metavar="GRASPS.h5", help="seed generation 0 with this grasp file's successes")
    p.add_argument("--bootstrap-as", choices=["auto", "genomes", "poses"], default="auto", help="seed with genomes (re-decoded here) or poses (default: genomes when the file has them for this space)")
    p.add_argument("--stop-after-bootstrap", action="store_true", help="stop right after evaluating the bootstrap population")
    p.add_argument("--augmentation", default=None, metavar="JSON", help="MESH is an augmentation of --bootstrap's object: the "
                   "augmentations.json of qdgset augment; the grasps are transferred with --transfer (docs/method.md)")
    p.add_argument("--transfer", default="default", metavar="VARIANT", help="transfer variant with --augmentation, BASE[+OPTION...] "
                   "(default: generate's; paper = the QDGset paper's)")
    p.add_argument("--prior", default=None, metavar="MODEL", help="learned bootstrap: a model (qdgset train) picks generation 0 "
                   "among --prior-candidates random genomes, one per voxel (docs/learning.md)")
    p.add_argument("--prior-candidates", type=int, default=20_000, help="genomes the prior scores (default 20000; no simulation)")
    # default: qdgset.search.prior.PRIOR_FILTER_FACTOR (not imported here: scikit-learn loads only with --prior)
    p.add_argument("--prior-filter", type=int, default=4, metavar="N", help="with --prior: each generation the model keeps "
                   "the best 1/N of N x the emitters' offspring, the rest never simulated (default 4; 0 = off)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, help="grasp file to write (.h5)")
    add_label_options(p)
    add_gripper_option(p)
    p.set_defaults(func=run_search_cmd)


def bootstrap_population(path: str, space_name: str | None, mode: str = "auto", gripper=None, mesh=None,
                         collides=None) -> tuple[np.ndarray | None, np.ndarray | None, str]:
    """(genomes, poses, description) of the successes of a grasp file, for a search's generation 0.

    A file made with another gripper than ``gripper`` gives poses mapped onto it
    (:func:`qdgset.grippers.retarget.map_poses`: grasp frames aligned at the pad centre; with the
    object's ``mesh``, widths beyond its opening dropped; with ``collides``, the gripper's collision
    query, poses cutting into the object backed off); genomes are only reused for the same gripper.
    """
    # lazy: see the module docstring
    from qdgset.dataset.graspfile import read_grasp_file
    from qdgset.grippers.retarget import file_gripper, map_poses

    g = read_grasp_file(path)
    s = g.success_archive()
    if len(s) == 0:
        raise ConfigError(f"--bootstrap {path}: the file holds no successful grasp")
    target = load_gripper(gripper)
    source = file_gripper(g.run)
    if source.digest != target.digest:
        if mode == "genomes":
            raise ConfigError(f"--bootstrap {path}: made with gripper {source.name!r}, not {target.name!r}: "
                              "its genomes do not carry over (use --bootstrap-as poses or auto)")
        poses, kept = map_poses(s.transforms, source, target, mesh, collides=collides)
        if len(poses) == 0:
            raise ConfigError(f"--bootstrap {path}: none of its {len(s)} grasps fits {target.name!r}'s opening")
        return None, poses, f"{len(poses)} poses mapped from {source.name} to {target.name} ({len(s) - len(poses)} too wide)"
    same_space = space_name is not None and g.run.get("space") == space_name and s.genomes is not None
    if mode == "genomes" and not same_space:
        raise ConfigError(f"--bootstrap {path}: no genomes of the {space_name} space in the file (run/space = {g.run.get('space')!r})")
    if mode in ("genomes", "auto") and same_space:
        ok = ~np.isnan(s.genomes).any(axis=1)
        return s.genomes[ok], None, f"{int(ok.sum())} genomes"
    return None, s.transforms, f"{len(s)} poses"


def _check_args(args: argparse.Namespace) -> Path:
    """Refuse bad arguments before minutes of preparation and search; the grasp file to write.

    The loop's own checks (budget, re-trial counts, batch size) run here by building its
    :class:`~qdgset.search.records.LoopSettings`, so they are stated once, in the search layer.
    """
    from qdgset.search.records import LoopSettings  # lazy: see the module docstring

    try:
        LoopSettings(budget=args.budget, batch_size=args.batch, robust_k=args.robust_k, final_dr=args.dr)
    except ConfigError as exc:
        raise ConfigError(f"{exc} (--budget, --batch, --robust-k, --dr)") from exc
    from qdgset.sim.engines import engine_protocol  # lazy: see the module docstring

    engine_protocol(args.protocol, args.gripper, args.p0, args.confidence)  # the protocol, --p0 and --confidence, before any work
    if args.threads < 1:
        raise ConfigError("--threads must be at least 1")
    if args.stop_after_bootstrap and not args.bootstrap:
        raise ConfigError("--stop-after-bootstrap needs --bootstrap GRASPS.h5")
    if args.augmentation and not args.bootstrap:
        raise ConfigError("--augmentation needs --bootstrap GRASPS.h5 (the core object's grasps)")
    if args.augmentation:
        from qdgset.pipeline.bootstrap import variant_name  # lazy: see the module docstring

        variant_name(args.transfer)
        if not Path(args.augmentation).is_file():
            raise ConfigError(f"--augmentation {args.augmentation}: no such file")
        augmentation_entry(args.augmentation, args.mesh)  # the file lists MESH
    if args.prior and args.bootstrap:
        raise ConfigError("give --prior or --bootstrap, not both")
    if args.prior_filter < 0:
        raise ConfigError(f"--prior-filter must be at least 0 (0: no filter), got {args.prior_filter}")
    if not Path(args.mesh).exists():
        raise ConfigError(f"{args.mesh}: no such mesh file")
    if args.bootstrap and not Path(args.bootstrap).is_file():
        raise ConfigError(f"--bootstrap {args.bootstrap}: no such grasp file")
    return check_output_file(args.out, suffixes=(".h5", ".hdf5"))


def run_search_cmd(args: argparse.Namespace) -> int:
    # lazy (see the module docstring): the object, the engine, the search
    from qdgset.objects.prepare import prepare_object
    from qdgset.search.methods import build_search, get_method
    from qdgset.sim.engines import is_hand, make_engine

    method = get_method(args.method)
    out = _check_args(args)
    model = None
    if args.prior:  # read (and refused if unreadable) before minutes of preparation
        from qdgset.learn.model import load_model  # lazy: see the module docstring

        model = load_model(args.prior)
    gripper = load_any_gripper(args.gripper)
    if is_hand(gripper) and (args.prior or args.bootstrap or args.augmentation):
        raise ConfigError(f"--gripper {args.gripper} is a hand: --prior, --bootstrap and --augmentation are for "
                          "parallel-jaw grippers only (so far)")
    obj = prepare_object(args.mesh, mass=args.mass, density=args.density, friction=args.friction)
    ev = make_engine(obj, gripper, args.protocol, threads=args.threads, robust_k=args.robust_k, p0=args.p0,
                     confidence=args.confidence)
    init_g = init_p = None
    boot: dict = {}
    if model is not None:
        from qdgset.search.prior import prior_population  # lazy: see the module docstring

        init_g, info = prior_population(model, ev, method.name, candidates=args.prior_candidates,
                                        size=args.batch, seed=args.seed)
        boot = {"prior": {"model": str(Path(args.prior).resolve()), **info}}
        print(f"prior: {info['chosen']} of {info['decoded']} scored genomes chosen (mean P(robust) "
              f"{info['mean_score_chosen'] or 0:.2f} against {info['mean_score_all'] or 0:.2f}) in {info['cpu_s']:.1f} s of CPU")
    if args.augmentation:
        t0 = time.perf_counter()
        result, boot = _transfer_search(args, method, ev)
        _write_result(args, out, obj, ev, result, time.perf_counter() - t0, boot, method)
        return 0
    if args.bootstrap:
        init_g, init_p, desc = bootstrap_population(args.bootstrap, method.space, args.bootstrap_as, gripper, obj.mesh,
                                                    ev.collides)
        boot = {"bootstrap_from": str(args.bootstrap), "bootstrap_population": desc}
    overrides = {} if args.dr_policy is None else {"dr_policy": args.dr_policy}
    search = build_search(
        method, ev, budget=args.budget, seed=args.seed, robust_k=args.robust_k, final_dr=args.dr,
        batch_size=args.batch, initial_genomes=init_g, initial_poses=init_p,
        stop_after_initial=args.stop_after_bootstrap, **overrides,
    )
    if model is not None and args.prior_filter:
        from qdgset.search.prior import PriorFilter  # lazy: see the module docstring

        search.scheduler = PriorFilter(search.scheduler, model, ev, factor=args.prior_filter)
    t0 = time.perf_counter()
    result = _run_with_progress(search, args.budget, quiet=args.quiet, label=method.name)
    if model is not None and args.prior_filter:
        boot["prior"].update(filter=args.prior_filter, filter_cpu_s=search.scheduler.cpu_s, filter_scored=search.scheduler.scored)
        print(f"prior filter: {search.scheduler.scored:,} offspring scored to simulate 1 in {args.prior_filter}, "
              f"{search.scheduler.cpu_s:.1f} s of CPU")
    _write_result(args, out, obj, ev, result, time.perf_counter() - t0, boot, method)
    return 0


def _write_result(args: argparse.Namespace, out: Path, obj, ev, result, elapsed: float, boot: dict, method) -> None:
    """The grasp file of a finished search, and its summary lines."""
    # lazy (see the module docstring): the grasp file
    from qdgset.dataset.graspfile import GraspSet, ObjectInfo, file_sha256, write_grasp_file
    from qdgset.dataset.runrecord import gripper_fields, hand_block, search_record

    rows = result.output_rows(args.keep)
    smp = result.samples
    record = search_record(result, ev.gripper, elapsed_s=elapsed, budget=args.budget, keep=args.keep,
                           decomposition=obj.decomposition, extra=boot)
    grasps = GraspSet(
        transforms=smp["poses"][rows],
        labels={k: v[rows] for k, v in smp["labels"].items()},
        obj=ObjectInfo.from_prepared(obj, Path(args.mesh).name, sha256=file_sha256(args.mesh)),
        run=record.attrs(),
        genomes=smp["genomes"][rows] if result.space else None,
        extra_qualities={"search/elite": np.isin(rows, result.elite_rows()).astype(np.int8),
                         "search/generation": smp["generation"][rows]},
        **gripper_fields(ev.gripper),
        hand=hand_block(ev, smp["poses"][rows]),
    )
    write_grasp_file(out, grasps, mesh_path=args.mesh)
    _print_summary(result, obj.name, elapsed)
    print(f"wrote {out} ({len(rows)} grasps: {int(grasps.labels['success'].sum())} in the success archive)")


def augmentation_entry(path: str, mesh: str) -> tuple[dict, dict]:
    """(the file's record, the entry of MESH) of an ``augmentations.json`` (``qdgset augment``): the
    entry whose ``file`` is MESH's file name; ConfigError when there is none."""
    import json

    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
        entries = list(doc["augmentations"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"--augmentation {path}: not an augmentations.json of qdgset augment ({exc})") from exc
    name = Path(mesh).name
    for e in entries:
        if e.get("file") == name:
            return doc, e
    raise ConfigError(f"--augmentation {path}: no augmentation of file {name!r} (it lists "
                      f"{', '.join(str(e.get('file')) for e in entries[:5])})")


def _transfer_search(args: argparse.Namespace, method, ev) -> tuple:
    """The transfer of --bootstrap's success archive onto this augmentation (--augmentation,
    --transfer), as ``qdgset generate`` does it: (SearchResult, run/ extras)."""
    # lazy: see the module docstring
    import dataclasses
    import json

    from qdgset.dataset.graspfile import read_grasp_file
    from qdgset.objects.load import load_object_mesh
    from qdgset.pipeline.bootstrap import core_search_cost, parse_variant, plan_transfer, run_transfer
    from qdgset.search.spaces import make_space

    doc, entry = augmentation_entry(args.augmentation, args.mesh)
    units = (doc.get("units_converted") or "m->m").split("->")[0]
    core_mesh, _ = load_object_mesh(doc["source"], units=units)
    core = read_grasp_file(args.bootstrap)
    cg = core.success_archive()
    if len(cg) == 0:
        raise ConfigError(f"--bootstrap {args.bootstrap}: the file holds no successful grasp")
    v = parse_variant(args.transfer)
    if args.stop_after_bootstrap:
        v = dataclasses.replace(v, search=False)
    decode = make_space(method.space, ev.obj, gripper=ev.gripper).to_poses if v.mapping == "genome" and method.space else None
    plan = plan_transfer(cg.transforms, cg.labels, factors=entry["factors"], center=entry["center"], gripper=ev.gripper,
                         variant=v, core_mesh=core_mesh, mesh=ev.obj.mesh, collides=ev.collides, core_genomes=cg.genomes,
                         decode=decode, stop_cost=core_search_cost(core.run, int(cg.labels["robust"].sum())))
    with Progress(f"qdgset search {method.name} (transfer {v.name})", total=args.budget, unit="trials", quiet=args.quiet) as prog:
        result, summary = run_transfer(ev, method.name, plan, budget=args.budget, seed=args.seed, batch_size=args.batch,
                                       robust_k=args.robust_k, final_dr=args.dr,
                                       progress=lambda rep: prog.update(completed=min(rep.evaluations_total, args.budget),
                                                                        robust=int(rep.robust)))
    print(f"transfer {summary['variant']}: {summary['transferred']} of {summary['candidates']} grasps transferred "
          f"({summary['screened']} rejected by the collision query, not simulated), {summary['carried_over']} carried over "
          f"in {summary['transfer_trials']} trials")
    return result, {"bootstrap_from": str(args.bootstrap), "bootstrap_population": f"{summary['candidates']} poses ({v.name})",
                    "transfer": json.dumps(summary, sort_keys=True)}


def _print_summary(result, name: str, elapsed: float) -> None:
    c = result.counters
    st = result.archive.stats()
    print(
        f"{result.method} on {name}: {st.successful} successful voxels, {st.robust} robust, "
        f"{c.evaluations_total} simulated trials ({c.evaluations_valid_first} valid first evaluations, "
        f"{c.dr_retrials + c.final_dr_retrials} re-trials), {elapsed:.1f} s"
    )
    print_unstable(c.unstable_rollouts)


def _run_with_progress(search, budget: int, *, quiet: bool, label: str):
    """Run the search with a progress bar on a terminal, or a line on stderr every 10 s in a log:
    trials spent (read live from the search's counters, which move every evaluated slice of
    poses), successful and robust voxels (at each generation), ETA from the budget."""
    state: dict = {"successful": 0, "robust": 0}

    def poll() -> dict:
        spent = int(search.counters.evaluations_total)
        return {"completed": min(spent, budget), "successful": state["successful"], "robust": state["robust"]}

    with Progress(f"qdgset search {label}", total=budget, unit="trials", quiet=quiet, poll=poll) as prog:
        def update(rep) -> None:
            state.update(successful=int(rep.successful), robust=int(rep.robust))
            prog.update(completed=min(rep.evaluations_total, budget), successful=state["successful"],
                        robust=state["robust"])

        result = search.run(update)
        prog.update(completed=min(result.counters.evaluations_total, budget))
    return result
