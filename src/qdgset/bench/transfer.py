"""``qdgset bench transfer``: grasp transfer onto augmented objects against searching from scratch.

QDGset's bootstrapping (docs/method.md, "Grasp transfer"): a core object's success archive is
evaluated once on each augmentation ``D = diag(a1, a2, a3)`` (about the bounding-box centre) as the
initial population, and the search stops right after. For each object (YCB mug, cracker box, tennis ball, Rubik's cube
from the YCB folder when present, :mod:`qdgset.bench.objects`; pybullet_data's mug; or a procedural shape / a mesh
``PATH[@MASS_KG]``):

1. a core search from scratch of ``--core-budget`` simulated trials;
2. ``--augmentations`` K augmentations (factors in ``--range``, seeded by ``(seed, object, k)`` as
   the generate pipeline does; the augmented object's convex parts are the core's mapped through
   ``D``, its mass the core's times ``a1 a2 a3``, i.e. the density is kept);
3. on each augmentation: (a) the core's success archive transferred and evaluated once, the search
   stopped (every simulated trial counted: invalid poses, nominal trials and randomised
   re-trials, as the search counts them); (b) a search from scratch of the same method on the same
   augmented object, its budget the number of trials (a) used.

Figures: evaluations (simulated trials) per robust grasp (robust voxels of the archive: the elite
holds both shakes and k of k randomised re-trials) for (a) and (b), and their ratio (the paper: ≤
0.8, "up to 20% fewer"); pooled per object as Σ trials / Σ robust over its augmentations (the
paper's 5059/309 against 20.7), and averaged over objects with each object weighted equally. The
core search's cost is not charged to the augmentations (it is paid once for the core's own grasps),
as in the paper. Also: robust and successful voxels, carried-over grasps (successes among the
transferred poses), the carried-over fraction, and the transfer success rate (fraction of
augmentations with ≥ ``--threshold`` carried-over grasps; 500 in the paper, so small core budgets
give archives too small to ever reach it: read the fraction then).

How a grasp follows the deformation (three mappings, each measured as (a) against its own scratch
run of the same trial count):

- ``pad-centre`` (what the pipeline uses, :func:`qdgset.pipeline.bootstrap.transfer_poses`): the pad
  centre moves to ``c + D (p - c)``, the orientation is kept;
- ``genome``: the core's genomes re-decoded on the augmented object (``qdgset search --bootstrap-as
  genomes``): the box genes pick the same relative point of the new bounding box, snapped to the new
  surface, with the new normal; only for methods with a genome space;
- ``unchanged``: the pose as it was on the core object (the reference code's choice).

The best mapping is the one with the fewest evaluations per robust grasp pooled over every object
and augmentation. (b)'s budget is exactly (a)'s trial count; the search loop may overshoot a budget
by the re-trials of its last generation, so (b)'s actual trials are reported and used.

Quick run (about a minute on one core): ``qdgset bench transfer --objects box_small --core-budget
1000 --augmentations 2``. Every run on one thread, one after another (no parallel jobs).

Imports of the simulator, the search and meshes are made inside the functions that need them:
``qdgset`` imports every ``qdgset.bench`` module when it builds its parser (each registers its
``bench`` section), and MuJoCo and trimesh would add seconds to ``qdgset --help``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from qdgset.bench.objects import YCB_KEYS
from qdgset.bench.objects import resolve_objects as _resolve_bench_objects
from qdgset.bench.transfer_grippers import parse_pairs, print_table, run_across
from qdgset.errors import ConfigError
from qdgset.progress import Progress
from qdgset.util import jsonable
from qdgset.sim.protocol import DEFAULT_PROTOCOL

DEFAULT_OBJECTS = "ycb_mug,ycb_cracker_box,ycb_tennis_ball,ycb_rubiks_cube,pybullet_mug"
MAPPINGS = ("pad-centre", "genome", "unchanged")
#: The mapping the generate pipeline uses (qdgset.pipeline.bootstrap.transfer_poses).
PIPELINE_MAPPING = "pad-centre"


def register(sub) -> None:
    from qdgset.search.methods import DEFAULT_METHOD  # lazy: see the module docstring

    p = sub.add_parser(
        "transfer",
        help="grasp transfer onto augmented objects: evaluations per robust grasp, bootstrapped vs from scratch",
        description="Bootstrap each augmentation with its core object's success archive (evaluated once, then stopped) and "
        "compare with a search from scratch of the same number of simulated trials; also compare three ways a pose can follow the deformation.",
    )
    p.add_argument("--objects", default=DEFAULT_OBJECTS, help=f"comma-separated: {', '.join(YCB_KEYS)}, pybullet_mug, a procedural shape (e.g. box_small), or PATH[@MASS_KG] (default {DEFAULT_OBJECTS})")
    p.add_argument("--core-budget", type=int, default=20_000, help="simulated trials of each core search (default 20000)")
    p.add_argument("--augmentations", type=int, default=10, help="augmentations per object (default 10, as in the paper)")
    p.add_argument("--range", nargs=2, type=float, default=(0.5, 1.5), metavar=("LO", "HI"), help="range of the scale factors (default 0.5 1.5)")
    p.add_argument("--seed", type=int, default=0, help="seed of the searches, re-trials and augmentations (default 0)")
    p.add_argument("--method", default=DEFAULT_METHOD, help=f"search method of the core, bootstrapped and scratch runs (default {DEFAULT_METHOD})")
    p.add_argument("--mappings", default=",".join(MAPPINGS), help=f"comma-separated subset of {', '.join(MAPPINGS)} (default all)")
    p.add_argument("--threshold", type=int, default=500, help="carried-over grasps for a transfer to count as successful (default 500)")
    p.add_argument("--robust-k", type=int, default=3, help="re-trials that must all hold for a robust grasp (default 3)")
    p.add_argument("--protocol", default=DEFAULT_PROTOCOL, help=f"trial protocol (default {DEFAULT_PROTOCOL})")
    p.add_argument("--threads", type=int, default=1, help="simulation threads (default 1)")
    p.add_argument("--json", default=None, metavar="OUT", help="also write every figure to this JSON file")
    p.add_argument("--quiet", action="store_true", help="no per-run progress lines")
    p.add_argument("--across-grippers", default=None, metavar="A:B,...",
                   help="instead of augmentations: gripper A's archive mapped onto gripper B against B from scratch, for each pair "
                        "(e.g. panda:wsg50,wsg50:panda; docs/grippers.md)")
    p.set_defaults(func=run)


# ---------------------------------------------------------------------------------------- objects
def resolve_objects(names: list[str], log=print) -> list[tuple[str, object, float | None]]:
    """(name, mesh path or trimesh, mass or None) for each available object; logs what it skips
    (:func:`qdgset.bench.objects.resolve_objects`; a procedural shape's mass comes from its density)."""
    from qdgset.objects.builtin import PROCEDURAL, procedural_mesh  # lazy: see the module docstring

    return _resolve_bench_objects(names, builtin=lambda n: (procedural_mesh(n), None) if n in PROCEDURAL else None, log=log)


def augmented_object(core, aug):
    """The PreparedObject of augmentation ``aug`` of ``core``: its mesh, the core's convex parts
    mapped through ``D`` (an affine map keeps them convex), the core's density (mass × a1 a2 a3)."""
    from qdgset.objects.prepare import prepare_augmented  # lazy: see the module docstring

    return prepare_augmented(
        aug.mesh, core.parts, aug.factors, aug.center, mass=float(core.mass * np.prod(np.asarray(aug.factors, float))),
        density=core.density, friction=core.friction, name=f"{core.name}_aug{aug.index:03d}",
        core_decomposition=core.decomposition,
    )


# ---------------------------------------------------------------------------------------- runs
def _epr(trials: float, robust: float) -> float:
    return float(trials) / float(robust) if robust else math.inf


def _run_record(result) -> dict:
    c = result.counters
    st = result.archive.stats()
    rec = {
        "trials": int(c.evaluations_total),
        "valid_first": int(c.evaluations_valid_first),
        "retrials": int(c.dr_retrials + c.final_dr_retrials),
        "successful": int(st.successful),
        "robust": int(st.robust),
        "elapsed_s": float(result.elapsed_s),
    }
    rec["evals_per_robust"] = _epr(rec["trials"], rec["robust"])
    return rec


def run_object(name, mesh, mass, *, core_budget: int, augmentations: int, seed: int, method: str, mappings, threshold: int,
               robust_k: int = 3, protocol: str = DEFAULT_PROTOCOL, threads: int = 1, low: float = 0.5, high: float = 1.5, log=print) -> dict:
    """Core search, then (a) bootstrapped-and-stopped and (b) scratch runs on each augmentation."""
    # lazy: see the module docstring
    from qdgset.objects.augment import augment_mesh
    from qdgset.objects.prepare import prepare_object
    from qdgset.pipeline.bootstrap import transfer_poses, transfer_summary
    from qdgset.search.methods import build_search, get_method
    from qdgset.sim.trial import Evaluator

    spec = get_method(method)
    t0 = time.perf_counter()
    core_obj = prepare_object(mesh, mass=mass, name=name)
    ev = Evaluator(core_obj, protocol, threads=threads, robust_k=robust_k)
    core = build_search(spec, ev, budget=core_budget, seed=seed, robust_k=robust_k).run()
    core_rec = _run_record(core)
    rows = core.elite_rows()
    core_poses = core.samples["poses"][rows]
    core_genomes = core.samples["genomes"][rows] if core.space else None
    if core_genomes is not None:
        core_genomes = core_genomes[~np.isnan(core_genomes).any(axis=1)]
    n_tr = len(core_poses)
    log(f"{name}: core {spec.name}, {core_rec['trials']} trials → {core_rec['successful']} successful, {core_rec['robust']} robust voxels "
        f"({core_rec['elapsed_s']:.0f} s)")

    augs = []
    for k in range(augmentations):
        aug = augment_mesh(core_obj.mesh, k, seed=seed, low=low, high=high, key=name)
        aobj = augmented_object(core_obj, aug)
        aev = Evaluator(aobj, protocol, threads=threads, robust_k=robust_k)
        rec = {"index": k, "factors": [float(x) for x in aug.factors], "transferred": n_tr, "mappings": {}}
        scratch_cache: dict[int, dict] = {}
        for m in mappings:
            if m == "genome" and core_genomes is None:
                rec["mappings"][m] = None  # the method has no genome space
                continue
            if m == "pad-centre":
                kw = {"initial_poses": transfer_poses(core_poses, aug.factors, aug.center, tcp_z=aev.gripper.tcp_z)}
            elif m == "unchanged":
                kw = {"initial_poses": core_poses.copy()}
            else:
                kw = {"initial_genomes": core_genomes}
            n_init = len(next(iter(kw.values())))
            boot = build_search(spec, aev, budget=max(1, n_init * (1 + robust_k)), seed=seed, robust_k=robust_k,
                                stop_after_initial=True, **kw).run()
            a = _run_record(boot)
            g0 = boot.samples["generation"] == 0
            ts = transfer_summary(np.asarray(boot.samples["labels"]["success"])[g0], n_init, threshold)
            a.update(transferred=ts["transferred"], carried_over=ts["carried_over"], carried_over_fraction=ts["rate"],
                     transfer_success=ts["success"])
            budget = a["trials"]
            if budget not in scratch_cache:
                if budget >= 1:
                    scratch_cache[budget] = _run_record(build_search(spec, aev, budget=budget, seed=seed, robust_k=robust_k).run())
                else:
                    scratch_cache[budget] = {"trials": 0, "valid_first": 0, "retrials": 0, "successful": 0, "robust": 0,
                                             "elapsed_s": 0.0, "evals_per_robust": math.inf}
            b = dict(scratch_cache[budget], budget=budget)
            ratio = a["evals_per_robust"] / b["evals_per_robust"] if math.isfinite(a["evals_per_robust"]) and math.isfinite(b["evals_per_robust"]) else math.nan
            rec["mappings"][m] = {"bootstrap": a, "scratch": b, "ratio": ratio}
            log(f"  aug {k} D={np.round(aug.factors, 2).tolist()} {m:>10}: {a['carried_over']}/{n_init} carried over, "
                f"{a['trials']} trials → {a['robust']} robust (scratch {b['trials']} trials → {b['robust']} robust), ratio {ratio:.2f}")
        augs.append(rec)
    return {"name": name, "mass": core_obj.mass, "parts": len(core_obj.parts), "method": spec.name, "core": core_rec,
            "transferred": n_tr, "augmentations": augs, "summary": summarise(augs, mappings, threshold),
            "elapsed_s": time.perf_counter() - t0}


def summarise(augs: list[dict], mappings, threshold: int) -> dict:
    """Per mapping, pooled over augmentations: Σ trials / Σ robust for (a) and (b), their ratio,
    mean robust/successful voxels, carried-over grasps and fraction, transfer success rate."""
    out = {}
    for m in mappings:
        recs = [r["mappings"].get(m) for r in augs]
        recs = [r for r in recs if r is not None]
        if not recs:
            out[m] = None
            continue
        A = [r["bootstrap"] for r in recs]
        B = [r["scratch"] for r in recs]
        s = lambda xs, k: float(sum(x[k] for x in xs))  # noqa: E731
        epr_a, epr_b = _epr(s(A, "trials"), s(A, "robust")), _epr(s(B, "trials"), s(B, "robust"))
        ratios = [r["ratio"] for r in recs if math.isfinite(r["ratio"])]
        tr = s(A, "transferred")
        out[m] = {
            "augmentations": len(recs),
            "trials_a": s(A, "trials") / len(A),
            "trials_b": s(B, "trials") / len(B),
            "robust_a": s(A, "robust") / len(A),
            "robust_b": s(B, "robust") / len(B),
            "successful_a": s(A, "successful") / len(A),
            "successful_b": s(B, "successful") / len(B),
            "evals_per_robust_a": epr_a,
            "evals_per_robust_b": epr_b,
            "ratio": epr_a / epr_b if math.isfinite(epr_a) and math.isfinite(epr_b) else math.nan,
            "ratio_median_per_augmentation": float(np.median(ratios)) if ratios else math.nan,
            "bootstrap_better": float(np.mean([a["robust"] > b["robust"] for a, b in zip(A, B)])),
            "carried_over": s(A, "carried_over") / len(A),
            "carried_over_fraction": s(A, "carried_over") / tr if tr else 0.0,
            "transfer_success_rate": float(np.mean([a["carried_over"] >= threshold for a in A])),
        }
    return out


def average_over_objects(objects: list[dict], mappings) -> dict:
    """Each object weighted equally: the mean of the per-object pooled figures. A figure that is not
    finite for an object (no robust grasp: infinite evaluations per robust grasp, no ratio) is left
    out of its mean; ``partial`` lists those figures with how many objects they average."""
    out = {}
    for m in mappings:
        ss = [o["summary"].get(m) for o in objects]
        ss = [s for s in ss if s is not None]
        if not ss:
            out[m] = None
            continue
        avg, partial = {}, {}
        for k in (k for k in ss[0] if k != "augmentations"):
            vals = [s[k] for s in ss if s[k] is not None and math.isfinite(s[k])]
            avg[k] = float(np.mean(vals)) if vals else math.nan
            if len(vals) < len(ss):
                partial[k] = len(vals)
        avg["objects"] = len(ss)
        avg["partial"] = partial
        out[m] = avg
    return out


def run_bench(objects: list[str], *, core_budget: int, augmentations: int, seed: int, method: str, threshold: int,
              mappings=MAPPINGS, robust_k: int = 3, protocol: str = DEFAULT_PROTOCOL, threads: int = 1,
              low: float = 0.5, high: float = 1.5, log=print) -> dict:
    """Every figure of the bench as a JSON-able dict (``objects``, ``average``, ``settings``)."""
    from qdgset.search.methods import get_method  # lazy: see the module docstring

    spec = get_method(method)
    if core_budget < 1:
        raise ConfigError("--core-budget must be at least 1 simulated trial")
    if augmentations < 1:
        raise ConfigError("--augmentations must be at least 1")
    if threshold < 0:
        raise ConfigError("--threshold must be ≥ 0")
    mappings = list(dict.fromkeys(mappings))
    bad = [m for m in mappings if m not in MAPPINGS]
    if bad or not mappings:
        raise ConfigError(f"--mappings: unknown {', '.join(bad) or '(none given)'}; known: {', '.join(MAPPINGS)}")
    if "genome" in mappings and spec.space is None:
        log(f"method {spec.name} has no genome space: the genome mapping is not measured")
    resolved = resolve_objects(objects, log=log)
    if not resolved:
        raise ConfigError("no object available to benchmark")
    t0 = time.perf_counter()
    objs = [
        run_object(name, mesh, mass, core_budget=core_budget, augmentations=augmentations, seed=seed, method=spec.name,
                   mappings=mappings, threshold=threshold, robust_k=robust_k, protocol=protocol, threads=threads,
                   low=low, high=high, log=log)
        for name, mesh, mass in resolved
    ]
    return {
        "settings": {"objects": [o["name"] for o in objs], "core_budget": core_budget, "augmentations": augmentations,
                     "range": [low, high], "seed": seed, "method": spec.name, "threshold": threshold, "robust_k": robust_k,
                     "protocol": protocol, "mappings": mappings, "pipeline_mapping": PIPELINE_MAPPING},
        "objects": objs,
        "average": average_over_objects(objs, mappings),
        "elapsed_s": time.perf_counter() - t0,
    }


# ---------------------------------------------------------------------------------------- output
def _f(x, fmt="{:.1f}") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return fmt.format(x)


def _fa(s: dict, key: str, fmt="{:.1f}") -> str:
    """A figure of a summary; on an average, marked with the number of objects it averages when
    some objects had no finite value."""
    txt = _f(s[key], fmt)
    n = (s.get("partial") or {}).get(key)
    return txt if n is None else f"{txt} ({n}/{s['objects']})"


def print_tables(fig: dict, console) -> None:
    from rich.table import Table

    st = fig["settings"]
    pm = PIPELINE_MAPPING if PIPELINE_MAPPING in st["mappings"] else st["mappings"][0]
    t = Table(title=f"qdgset bench transfer — (a) core success archive mapped ({pm}), evaluated once, stopped; (b) {st['method']} from scratch, "
                    f"budget = trials of (a). Core budget {st['core_budget']}, {st['augmentations']} augmentations in {st['range']}, seed {st['seed']}")
    cols = ("object", "core trials", "core succ/rob", "carried", "carried frac", f"ok ≥{st['threshold']}", "trials a", "trials b",
            "robust a/b", "succ a/b", "evals/robust a", "evals/robust b", "ratio a/b", "fewer", "a>b")
    for c in cols:
        t.add_column(c, justify="left" if c == "object" else "right")

    def row(label, core, s):
        if s is None:
            return
        t.add_row(
            label, core[0], core[1], _f(s["carried_over"]), _f(s["carried_over_fraction"], "{:.2f}"),
            _f(s["transfer_success_rate"], "{:.0%}"), _f(s["trials_a"], "{:.0f}"), _f(s["trials_b"], "{:.0f}"),
            f"{_f(s['robust_a'])}/{_f(s['robust_b'])}", f"{_f(s['successful_a'])}/{_f(s['successful_b'])}",
            _fa(s, "evals_per_robust_a"), _fa(s, "evals_per_robust_b"), _fa(s, "ratio", "{:.2f}"),
            _f(1 - s["ratio"] if math.isfinite(s["ratio"]) else math.nan, "{:.0%}"), _f(s["bootstrap_better"], "{:.0%}"),
        )

    for o in fig["objects"]:
        row(o["name"], (str(o["core"]["trials"]), f"{o['core']['successful']}/{o['core']['robust']}"), o["summary"].get(pm))
    avg = fig["average"].get(pm)
    if avg is not None and len(fig["objects"]) > 1:
        t.add_section()
        row(f"average ({avg['objects']})", ("", ""), avg)
    console.print(t)
    console.print("carried = successes among the transferred poses (mean per augmentation; the core's successful voxels are transferred); "
                  "evals/robust = Σ simulated trials / Σ robust voxels over the augmentations (re-trials and invalid poses counted); "
                  "fewer = 1 − ratio (paper: up to 20%); a>b = augmentations where (a) has more robust voxels; average = objects weighted equally "
                  "((n/N): only n of N objects had a finite value, e.g. no robust grasp at all).",
                  highlight=False)

    t2 = Table(title="How a pose follows the deformation (each (a) against a scratch run of its own trial count; * = the pipeline's, pipeline.bootstrap.transfer_poses)")
    for c in ("object", "mapping", "carried frac", "carried over", "trials a", "robust a", "evals/robust a", "evals/robust b", "ratio a/b", "median ratio/aug"):
        t2.add_column(c, justify="left" if c in ("object", "mapping") else "right")
    groups = [(o["name"], o["summary"]) for o in fig["objects"]]
    if len(fig["objects"]) > 1:
        groups.append(("average", fig["average"]))
    for gi, (label, summ) in enumerate(groups):
        if gi:
            t2.add_section()
        for m in st["mappings"]:
            s = summ.get(m)
            name = m + (" *" if m == PIPELINE_MAPPING else "")
            if s is None:
                t2.add_row(label, name, "n/a (no genome space)", "", "", "", "", "", "", "")
                continue
            t2.add_row(label, name, _f(s["carried_over_fraction"], "{:.3f}"), _f(s["carried_over"]), _f(s["trials_a"], "{:.0f}"),
                       _f(s["robust_a"]), _fa(s, "evals_per_robust_a"), _fa(s, "evals_per_robust_b"), _fa(s, "ratio", "{:.2f}"),
                       _fa(s, "ratio_median_per_augmentation", "{:.2f}"))
    console.print(t2)
    pooled = pooled_over_objects(fig)
    if pooled:
        console.print("pooled over every object and augmentation (evaluations per robust grasp of (a), carried-over fraction): "
                      + "; ".join(f"{m} {_f(p['evals_per_robust_a'])}, {p['carried_over_fraction']:.3f}" for m, p in pooled.items()), highlight=False)
    best = best_mapping(fig)
    if best:
        console.print(f"best mapping (fewest evaluations per robust grasp, pooled): [bold]{best}[/]; the pipeline uses {PIPELINE_MAPPING}")


def pooled_over_objects(fig: dict) -> dict:
    """Per mapping, over every object and augmentation: Σ trials / Σ robust voxels of (a), and the
    carried-over fraction Σ carried / Σ transferred (objects with more trials weigh more)."""
    out = {}
    for m in fig["settings"]["mappings"]:
        A = [r["mappings"][m]["bootstrap"] for o in fig["objects"] for r in o["augmentations"] if r["mappings"].get(m)]
        if not A:
            continue
        trials, robust = sum(a["trials"] for a in A), sum(a["robust"] for a in A)
        tr = sum(a["transferred"] for a in A)
        out[m] = {"evals_per_robust_a": _epr(trials, robust), "carried_over_fraction": sum(a["carried_over"] for a in A) / tr if tr else 0.0}
    return out


def best_mapping(fig: dict) -> str | None:
    """The mapping with the fewest evaluations per robust grasp pooled over every object and augmentation."""
    pooled = pooled_over_objects(fig)
    cands = [(p["evals_per_robust_a"], -p["carried_over_fraction"], m) for m, p in pooled.items() if math.isfinite(p["evals_per_robust_a"])]
    return min(cands)[2] if cands else None


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    console = Console(width=200)
    prog = Progress("qdgset bench transfer", unit="steps", quiet=args.quiet)
    steps = {"n": 0}

    def log(msg: str) -> None:
        steps["n"] += 1
        prog.update(completed=steps["n"])
        if args.quiet:
            return
        if prog.tty:
            prog.log(msg)  # above the bar
        else:
            console.print(msg, highlight=False)

    if args.across_grippers:
        pairs = parse_pairs(args.across_grippers)
        if args.core_budget < 1:
            raise ConfigError("--core-budget must be at least 1 simulated trial")
        with prog:
            resolved = resolve_objects([s.strip() for s in args.objects.split(",") if s.strip()], log=log)
            fig = run_across(resolved, pairs, core_budget=args.core_budget,
                             seed=args.seed, method=args.method, robust_k=args.robust_k, protocol=args.protocol,
                             threads=args.threads, log=log)
        print_table(fig, console)
        console.print(f"total {fig['elapsed_s']:.0f} s")
        if args.json:
            Path(args.json).write_text(json.dumps(jsonable(fig), indent=2))
        return 0
    with prog:
        fig = _run_bench_args(args, log)
    fig["pooled"] = pooled_over_objects(fig)
    fig["best_mapping"] = best_mapping(fig)
    print_tables(fig, console)
    console.print(f"total {fig['elapsed_s']:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(jsonable(fig), indent=2))
    return 0


def _run_bench_args(args: argparse.Namespace, log) -> dict:
    return run_bench(
        [s.strip() for s in args.objects.split(",") if s.strip()], core_budget=args.core_budget, augmentations=args.augmentations,
        seed=args.seed, method=args.method, threshold=args.threshold, mappings=[s.strip() for s in args.mappings.split(",") if s.strip()],
        robust_k=args.robust_k, protocol=args.protocol, threads=args.threads, low=args.range[0], high=args.range[1], log=log,
    )
