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
frame; ``--stop-after-bootstrap`` ends the search right after evaluating them.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from qdgset import code_version
from qdgset.cli.evaluate import add_gripper_option, gripper_fields, gripper_run
from qdgset.errors import ConfigError

KEEP = ("archive+negatives", "archive", "all")


def register(sub: argparse._SubParsersAction) -> None:
    from qdgset.search.methods import DEFAULT_METHOD, METHODS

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
    p.add_argument("--robust-k", type=int, default=3, help="re-trials a grasp must all hold to count as robust during the search (default 3)")
    p.add_argument("--dr", type=int, default=0, help="re-trials for the final quality label of every success-archive elite (0 = keep the search's k; e.g. 10)")
    p.add_argument("--dr-policy", choices=["success", "fit2", "lazy"], default=None, help="which successes get re-trials during the search (default: the method's)")
    p.add_argument("--protocol", default="qdg-shake", help="trial protocol (default qdg-shake)")
    p.add_argument("--threads", type=int, default=1, help="simulation threads (default 1)")
    p.add_argument("--batch", type=int, default=500, help="offspring per generation (default 500)")
    p.add_argument("--keep", choices=KEEP, default="archive+negatives", help="rows written (default archive+negatives)")
    p.add_argument("--bootstrap", default=None, metavar="GRASPS.h5", help="seed generation 0 with this grasp file's successes")
    p.add_argument("--bootstrap-as", choices=["auto", "genomes", "poses"], default="auto", help="seed with genomes (re-decoded here) or poses (default: genomes when the file has them for this space)")
    p.add_argument("--stop-after-bootstrap", action="store_true", help="stop right after evaluating the bootstrap population")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, help="grasp file to write (.h5)")
    add_gripper_option(p)
    p.set_defaults(func=run_search_cmd)


def bootstrap_population(path: str, space_name: str | None, mode: str = "auto", gripper=None, mesh=None,
                         collides=None) -> tuple[np.ndarray | None, np.ndarray | None, str]:
    """(genomes, poses, description) of the successes of a grasp file, for a search's generation 0.

    A file made with another gripper than ``gripper`` gives poses mapped onto it
    (:func:`qdgset.grippers.transfer.map_poses`: grasp frames aligned at the pad centre; with the
    object's ``mesh``, widths beyond its opening dropped; with ``collides``, the gripper's collision
    query, poses cutting into the object backed off); genomes are only reused for the same gripper.
    """
    from qdgset.dataset.graspfile import read_grasp_file
    from qdgset.grippers.load import load_gripper
    from qdgset.grippers.transfer import file_gripper, map_poses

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


def run_search_cmd(args: argparse.Namespace) -> int:
    from qdgset.dataset.graspfile import GraspSet, ObjectInfo, file_sha256, write_grasp_file
    from qdgset.objects.prepare import prepare_object
    from qdgset.search.methods import build_search, get_method
    from qdgset.sim.trial import Evaluator

    from qdgset.grippers.load import load_gripper
    from qdgset.paths import check_output_file

    if args.budget < 1:
        raise ConfigError("--budget must be at least 1 simulated trial")
    if args.threads < 1:
        raise ConfigError("--threads must be at least 1")
    if args.dr < 0 or args.robust_k < 0:
        raise ConfigError("--dr and --robust-k must be ≥ 0")
    if args.dr and args.dr < args.robust_k:
        raise ConfigError(f"--dr ({args.dr}) must be 0 or at least --robust-k ({args.robust_k})")
    if args.stop_after_bootstrap and not args.bootstrap:
        raise ConfigError("--stop-after-bootstrap needs --bootstrap GRASPS.h5")
    spec = get_method(args.method)
    if not Path(args.mesh).exists():
        raise ConfigError(f"{args.mesh}: no such mesh file")
    out = check_output_file(args.out, suffixes=(".h5", ".hdf5"))  # before minutes of search
    init_g = init_p = None
    boot_desc = None
    if args.bootstrap and not Path(args.bootstrap).is_file():
        raise ConfigError(f"--bootstrap {args.bootstrap}: no such grasp file")
    gripper = load_gripper(args.gripper)
    obj = prepare_object(args.mesh, mass=args.mass, density=args.density, friction=args.friction)
    ev = Evaluator(obj, args.protocol, threads=args.threads, robust_k=args.robust_k, gripper=gripper)
    if args.bootstrap:
        init_g, init_p, boot_desc = bootstrap_population(args.bootstrap, spec.space, args.bootstrap_as, gripper, obj.mesh,
                                                         ev.collides)

    overrides = {} if args.dr_policy is None else {"dr_policy": args.dr_policy}
    search = build_search(
        spec, ev, budget=args.budget, seed=args.seed, robust_k=args.robust_k, final_dr=args.dr,
        batch_size=args.batch, initial_genomes=init_g, initial_poses=init_p,
        stop_after_initial=args.stop_after_bootstrap, **overrides,
    )
    t0 = time.perf_counter()
    result = _run_with_progress(search, args.budget, quiet=args.quiet, label=spec.name)
    elapsed = time.perf_counter() - t0

    rows = result.output_rows(args.keep)
    smp = result.samples
    labels = {k: smp["labels"][k][rows] for k in ("valid", "touched", "success", "fitness", "robust", "quality", "dr_holds", "dr_trials")}
    c = result.counters
    st = result.archive.stats()
    run = {
        "method": result.method,
        "protocol": result.protocol_id,
        "protocol_json": result.protocol_json,
        "seed": args.seed,
        "code_version": code_version(),
        "evaluations_total": c.evaluations_total,
        "evaluations_valid_first": c.evaluations_valid_first,
        "elapsed_s": elapsed,
        "budget": args.budget,
        "space": result.space or "",
        "robust_k": args.robust_k,
        "final_dr": args.dr,
        "dr_policy": result.settings.dr_policy,
        "keep": args.keep,
        "counters": c.as_dict(),
        "archive": {"cell_size": result.archive.cell_size, "side": result.archive.side, "center": result.archive.center.tolist(),
                    "filled": st.filled, "successful": st.successful, "robust": st.robust, "qd_score": st.qd_score},
        "emitters": dict(zip(result.emitter_names, result.emitter_pulls)),
        "elite": np.isin(rows, result.elite_rows()).astype(np.int8),
        **gripper_run(gripper),
    }
    if args.bootstrap:
        run["bootstrap_from"] = str(args.bootstrap)
        run["bootstrap_population"] = boot_desc
    elite = run.pop("elite")
    grasps = GraspSet(
        transforms=smp["poses"][rows],
        labels=labels,
        obj=ObjectInfo(
            file=Path(args.mesh).name, mass=obj.mass, com=obj.com, density=obj.density,
            friction=obj.friction, name=obj.name, sha256=file_sha256(args.mesh),
        ),
        run=run,
        genomes=smp["genomes"][rows] if result.space else None,
        extra_qualities={"search/elite": elite, "search/generation": smp["generation"][rows]},
        **gripper_fields(gripper),
    )
    write_grasp_file(out, grasps, mesh_path=args.mesh)
    print(
        f"{result.method} on {obj.name}: {st.successful} successful voxels, {st.robust} robust, "
        f"{c.evaluations_total} simulated trials ({c.evaluations_valid_first} valid first evaluations, "
        f"{c.dr_retrials + c.final_dr_retrials} re-trials), {elapsed:.1f} s"
    )
    print(f"wrote {out} ({len(rows)} grasps: {int(labels['success'].sum())} in the success archive)")
    return 0


def _run_with_progress(search, budget: int, *, quiet: bool, label: str):
    """Run the search with a progress bar on a terminal, or a line on stderr every 10 s in a log:
    trials spent (read live from the search's counters, which move every evaluated slice of
    poses), successful and robust voxels (at each generation), ETA from the budget."""
    from qdgset.progress import Progress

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
