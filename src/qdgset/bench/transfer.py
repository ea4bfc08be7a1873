"""``qdgset bench transfer``: grasp transfer onto augmented objects against searching them from scratch.

QDGset's bootstrapping (docs/method.md, "Grasp transfer"): a core object's grasps seed each of
its augmentations ``D = diag(a1, a2, a3)`` (about the bounding-box centre). Each *variant*
(:mod:`qdgset.pipeline.bootstrap`: which grasps, how they follow ``D``, whether the collision
pre-screen drops poses, whether the search goes on) is measured the same way. For each object and
seed:

1. a core search from scratch of ``--core-budget`` simulated trials (cached under ``--out``);
2. ``--augmentations`` K augmentations (factors in ``--range``, seeded by ``(seed, object, k)``;
   the augmented object's convex parts are the core's mapped through ``D``, its mass the core's
   times ``a1 a2 a3``, i.e. the density is kept);
3. on each augmentation and for each variant: (a) the transfer, every simulated trial counted
   (invalid poses, nominal trials, randomised re-trials, as the search counts them; poses the
   pre-screen rejects are not simulated and are counted apart, with the collision queries), then
   stopped or searched on until ``--aug-budget`` trials; (b) the same method from scratch on the
   same augmented object with the same trials: ``--aug-budget`` for a variant that searches on,
   else the trials (a) spent.

Figures, per object and pooled (Σ over augmentations and seeds) over each group (the YCB objects,
the built-in set, the ACRONYM objects) and over all: trials per robust grasp of (a) and (b),
robust voxels (= the robust grasps a grasp file keeps, one per 1 cm wrist voxel) of both, the
gain = (b)'s trials per robust grasp / (a)'s, i.e. how many times the robust grasps a scratch search
finds with the same trials (a) finds, CPU seconds per robust grasp of both (the pre-screen's
queries included in (a)'s), and where the transferred poses and their trials went (invalid,
missed, dropped in a shake, dropped in a re-trial, robust, screened, left out by the marginal-cost
stop), broken down by the core grasp's own labels and by how much ``D`` stretches the grasp's
closing and approach axes. The core search's cost is not charged to the augmentations (it is paid
once for the core's own grasps), as in the paper. What a ``generate`` job pays is reported too:
trials per robust grasp over the core searches and their augmentations together. The best variant
is, among those that meet the targets against scratch, the one whose job pays the fewest
(:func:`best_variant`).

The default protocol is the full one (YCB, built-in and ACRONYM objects, 3 augmentations, 3 seeds,
5,000-trial cores): many CPU hours. ``--out DIR`` keeps every finished run (``runs/*.jsonl``, one
file per object and seed, and ``cores/*.npz``), and ``--resume`` reuses them, so a long run can be
stopped and continued; ``--jobs N`` runs N objects/seeds at once; ``--report-only`` summarises
what ``DIR`` holds. Quick run (a few minutes on one core): ``qdgset bench transfer --objects
box_small --core-budget 1000 --augmentations 1 --seeds 1``.

``--across-grippers A:B`` measures one gripper's grasps as the start of another's search instead
(:mod:`qdgset.bench.transfer_grippers`).

Imports of the simulator, the search and meshes are made inside the functions that need them:
``qdgset`` imports every ``qdgset.bench`` module when it builds its parser (each registers its
``bench`` section), and MuJoCo and trimesh would add seconds to ``qdgset --help``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import time
from pathlib import Path

import numpy as np

from qdgset.bench.objects import YCB_KEYS, bench_objects
from qdgset.bench.transfer_grippers import parse_pairs, print_table, run_across
from qdgset.errors import ConfigError
from qdgset.paths import check_output_dir
from qdgset.progress import Progress
from qdgset.sim.protocol import DEFAULT_PROTOCOL, get_protocol
from qdgset.util import jsonable

DEFAULT_OBJECTS = "ycb,builtin,acronym"
#: The variants the bench measures by default: the paper's, its parts one at a time, and the default.
DEFAULT_VARIANTS = ("paper", "paper+search", "robust+screen", "ranked+centre+depth+screen", "robust+centre+depth+screen+search",
                    "ranked+screen+search", "default")
DEFAULT_CORE_BUDGET = 5000
#: Outcomes of a transferred pose, in the tables' order (qdgset.pipeline.bootstrap.OUTCOMES).
SHOWN_OUTCOMES = ("invalid", "missed", "dropped_in_shakes", "dropped_in_retrials", "not_retried", "robust", "skipped",
                  "screened", "not_transferred")
RECORD_VERSION = 1


def register(sub) -> None:
    from qdgset.search.methods import DEFAULT_METHOD  # lazy: see the module docstring

    p = sub.add_parser(
        "transfer",
        help="grasp transfer onto augmented objects: robust grasps per trial against a search from scratch, per variant",
        description="Transfer each core object's grasps onto its augmentations with each variant (qdgset.pipeline.bootstrap) and "
        "compare with a search from scratch given the same simulated trials; also where the transferred trials went.",
    )
    p.add_argument("--objects", default=DEFAULT_OBJECTS, help=f"comma-separated: ycb, builtin, acronym (groups), {', '.join(YCB_KEYS)}, "
                   f"builtin:NAME, acronym:PREFIX, pybullet_mug, a procedural shape (e.g. box_small), or PATH[@MASS_KG] (default {DEFAULT_OBJECTS})")
    p.add_argument("--acronym", default=None, help="ACRONYM folder for acronym objects (default: $QDGSET_ACRONYM or the shared folder)")
    p.add_argument("--core-budget", type=int, default=DEFAULT_CORE_BUDGET, help=f"simulated trials of each core search (default {DEFAULT_CORE_BUDGET})")
    p.add_argument("--aug-budget", default="auto", help="simulated trials per augmentation, the transfer included, for variants that search on "
                   "(+search); auto: the core budget (default)")
    p.add_argument("--augmentations", type=int, default=3, help="augmentations per object (default 3)")
    p.add_argument("--seeds", default="3", help="a count (3 → seeds 0,1,2) or a comma-separated list (default 3)")
    p.add_argument("--range", nargs=2, type=float, default=(0.5, 1.5), metavar=("LO", "HI"), help="range of the scale factors (default 0.5 1.5)")
    p.add_argument("--method", default=DEFAULT_METHOD, help=f"search method of the core, bootstrapped and scratch runs (default {DEFAULT_METHOD})")
    p.add_argument("--variants", default=",".join(DEFAULT_VARIANTS), help="comma-separated transfer variants, BASE[+OPTION...] "
                   f"(docs/method.md; default {','.join(DEFAULT_VARIANTS)})")
    p.add_argument("--threshold", default="auto", help="carried-over grasps for a transfer to count as successful (auto: 500 x core budget / 5000)")
    p.add_argument("--robust-k", type=int, default=3, help="re-trials that must all hold for a robust grasp (default 3)")
    p.add_argument("--protocol", default=DEFAULT_PROTOCOL, help=f"trial protocol (default {DEFAULT_PROTOCOL})")
    p.add_argument("--threads", type=int, default=1, help="simulation threads per run (default 1)")
    p.add_argument("--jobs", type=int, default=1, help="objects/seeds run in parallel processes (default 1)")
    p.add_argument("--out", default=None, help="folder keeping every finished run (runs/, cores/) and summary.json")
    p.add_argument("--resume", action="store_true", help="reuse the runs OUT holds that were made with the same settings")
    p.add_argument("--report-only", action="store_true", help="run nothing: summarise the matching runs OUT holds")
    p.add_argument("--json", default=None, metavar="FILE", help="also write every figure to this JSON file")
    p.add_argument("--quiet", action="store_true", help="no per-run lines")
    p.add_argument("--across-grippers", default=None, metavar="A:B,...",
                   help="instead of augmentations: gripper A's archive mapped onto gripper B against B from scratch, for each pair "
                        "(e.g. panda:wsg50,wsg50:panda; docs/grippers.md)")
    p.set_defaults(func=run)


# ---------------------------------------------------------------------------------------- settings
def parse_settings(args: argparse.Namespace) -> dict:
    """The bench's settings from the command line, checked before any run (ConfigError otherwise)."""
    # lazy: see the module docstring
    from qdgset.bench.search import _parse_seeds
    from qdgset.pipeline.bootstrap import variant_name
    from qdgset.pipeline.config import auto_transfer_threshold
    from qdgset.search.methods import get_method

    if args.core_budget < 1:
        raise ConfigError("--core-budget must be at least 1 simulated trial")
    if args.augmentations < 1:
        raise ConfigError("--augmentations must be at least 1")
    if args.jobs < 1 or args.threads < 1:
        raise ConfigError("--jobs and --threads must be at least 1")
    lo, hi = (float(x) for x in args.range)
    if not 0 < lo <= hi:
        raise ConfigError(f"--range {lo} {hi}: expected 0 < LO <= HI")
    aug_budget = args.core_budget if args.aug_budget == "auto" else _positive_int(args.aug_budget, "--aug-budget")
    threshold = auto_transfer_threshold(args.core_budget) if args.threshold == "auto" else _positive_int(args.threshold, "--threshold", 0)
    variants = list(dict.fromkeys(variant_name(v.strip()) for v in args.variants.split(",") if v.strip()))
    if not variants:
        raise ConfigError("--variants: none given")
    proto = get_protocol(args.protocol)
    return {"method": get_method(args.method).name, "protocol": proto.id, "protocol_json": proto.to_json(),
            "core_budget": int(args.core_budget), "aug_budget": int(aug_budget), "augmentations": int(args.augmentations),
            "seeds": _parse_seeds(args.seeds), "range": [lo, hi], "variants": variants, "threshold": int(threshold),
            "robust_k": int(args.robust_k), "threads": int(args.threads)}


def _positive_int(text: str, what: str, lo: int = 1) -> int:
    try:
        v = int(text)
    except ValueError as exc:
        raise ConfigError(f"{what} {text!r}: expected an integer or auto") from exc
    if v < lo:
        raise ConfigError(f"{what} must be at least {lo}, got {v}")
    return v


def settings_key(st: dict) -> str:
    """What a stored run must share with this bench to be reused (not the lists of objects, seeds, variants)."""
    keep = {k: st[k] for k in ("method", "protocol_json", "core_budget", "aug_budget", "range", "threshold", "robust_k")}
    return hashlib.sha256(json.dumps({"v": RECORD_VERSION, **keep}, sort_keys=True).encode()).hexdigest()[:16]


# ---------------------------------------------------------------------------------------- objects
def resolve_objects(names: list[str], acronym: str | None = None, log=print) -> list[tuple[str, str, object, float | None]]:
    """(name, group, mesh path or trimesh, mass or None) of every available object, groups expanded
    (:func:`qdgset.bench.objects.bench_objects`; a procedural shape's mass comes from its density)."""
    from qdgset.objects.builtin import PROCEDURAL, procedural_mesh  # lazy: see the module docstring

    out = []
    for name in names:
        group = name.split(":", 1)[0] if name.split(":", 1)[0] in ("ycb", "builtin", "acronym") else (
            "ycb" if name in YCB_KEYS else "other")
        for n, mesh, mass in bench_objects([name], acronym=acronym, log=log,
                                           builtin=lambda k: (procedural_mesh(k), None) if k in PROCEDURAL else None):
            out.append((n, group, mesh, None if mass is None or mass != mass else float(mass)))
    return list({o[0]: o for o in out}.values())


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
def _run_record(result, cpu_s: float) -> dict:
    c, st = result.counters, result.archive.stats()
    return {"trials": int(c.evaluations_total), "valid_first": int(c.evaluations_valid_first),
            "retrials": int(c.dr_retrials + c.final_dr_retrials), "successful": int(st.successful), "robust": int(st.robust),
            "robust_samples": int(np.sum(result.samples["labels"]["robust"])), "cpu_s": float(cpu_s)}


def _core(name: str, mesh, mass, seed: int, st: dict, out: Path | None, log) -> tuple[object, dict]:
    """The prepared core object and its search (``poses``, ``labels``, ``genomes``, ``history``,
    figures), read from ``OUT/cores`` when it holds this run, else run and stored there."""
    # lazy: see the module docstring
    from qdgset.objects.prepare import prepare_object
    from qdgset.search.methods import build_search
    from qdgset.sim.trial import Evaluator

    core_obj = prepare_object(mesh, mass=mass, name=name)
    path = None if out is None else out / "cores" / f"{name}_s{seed}_{settings_key(st)}.npz"
    if path is not None and path.is_file():
        with np.load(path, allow_pickle=False) as z:
            core = {k: z[k] for k in z.files}
        core = {"poses": core["poses"], "genomes": core["genomes"] if core["genomes"].size else None,
                "labels": {k[6:]: core[k] for k in core if k.startswith("label_")},
                "history": json.loads(str(core["history"])), "record": json.loads(str(core["record"]))}
        return core_obj, core
    ev = Evaluator(core_obj, st["protocol"], threads=st["threads"], robust_k=st["robust_k"])
    t0 = time.process_time()
    res = build_search(st["method"], ev, budget=st["core_budget"], seed=seed, robust_k=st["robust_k"]).run()
    rec = _run_record(res, time.process_time() - t0)
    rows = res.elite_rows()
    core = {"poses": res.samples["poses"][rows], "labels": {k: np.asarray(v)[rows] for k, v in res.samples["labels"].items()},
            "genomes": res.samples["genomes"][rows] if res.space else None,
            "history": [{"evaluations_total": h.evaluations_total, "robust": h.robust} for h in res.history], "record": rec}
    log(f"{name} seed {seed}: core {st['method']}, {rec['trials']} trials → {rec['successful']} successful, {rec['robust']} robust voxels "
        f"({rec['cpu_s']:.0f} s CPU)")
    if path is not None:
        import io

        from qdgset.atomic import write_bytes_atomic  # lazy: see the module docstring

        buf = io.BytesIO()
        np.savez(buf, poses=core["poses"], genomes=core["genomes"] if core["genomes"] is not None else np.zeros(0),
                 history=json.dumps(core["history"]), record=json.dumps(rec), **{f"label_{k}": v for k, v in core["labels"].items()})
        path.parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(path, buf.getvalue())
    return core_obj, core


def _bootstrap(aev, aobj, core_obj, core: dict, aug, variant: str, seed: int, st: dict) -> dict:
    """Run (a) for one variant on one augmentation: its run figures and the transfer summary."""
    # lazy: see the module docstring
    from qdgset.pipeline.bootstrap import core_search_cost, parse_variant, plan_transfer, run_transfer
    from qdgset.search.methods import get_method
    from qdgset.search.spaces import make_space

    v = parse_variant(variant)
    t0 = time.process_time()
    decode = None
    if v.mapping == "genome":
        space = get_method(st["method"]).space
        if space is None or core["genomes"] is None:
            return {"skipped": f"method {st['method']} has no genome space"}
        decode = make_space(space, aobj, gripper=aev.gripper).to_poses
    cost = core_search_cost({"history": core["history"], "evaluations_total": core["record"]["trials"]}, core["record"]["robust"])
    plan = plan_transfer(core["poses"], core["labels"], factors=aug.factors, center=aug.center, gripper=aev.gripper, variant=v,
                         core_mesh=core_obj.mesh, mesh=aobj.mesh, collides=aev.collides, core_genomes=core["genomes"],
                         decode=decode, stop_cost=cost)
    result, summary = run_transfer(aev, st["method"], plan, budget=st["aug_budget"] if v.search else 0, seed=seed,
                                   robust_k=st["robust_k"], threshold=st["threshold"])
    return {**_run_record(result, time.process_time() - t0), "transfer": summary}


def _scratch(aev, budget: int, seed: int, st: dict) -> dict:
    from qdgset.search.methods import build_search  # lazy: see the module docstring

    if budget < 1:
        return {"trials": 0, "valid_first": 0, "retrials": 0, "successful": 0, "robust": 0, "robust_samples": 0, "cpu_s": 0.0}
    t0 = time.process_time()
    res = build_search(st["method"], aev, budget=budget, seed=seed, robust_k=st["robust_k"]).run()
    return _run_record(res, time.process_time() - t0)


def run_unit(name: str, group: str, mesh, mass, seed: int, st: dict, done: list[dict], out: Path | None,
             log=print) -> list[dict]:
    """Every run of one object and seed that ``done`` lacks: the core search, then on each
    augmentation each variant's (a) and the scratch runs (b) they need; each record is appended to
    ``OUT/runs/<object>_s<seed>.jsonl`` as it finishes. Returns the new records."""
    # lazy: see the module docstring
    from qdgset.objects.augment import augment_mesh
    from qdgset.sim.trial import Evaluator

    have = {(r["kind"], r["index"], r.get("variant"), r.get("budget")) for r in done}
    new: list[dict] = []
    base = {"object": name, "group": group, "seed": int(seed), "key": settings_key(st)}
    core_obj = core = None
    for k in range(st["augmentations"]):
        todo = [v for v in st["variants"] if ("aug", k, v, None) not in have]
        if not todo and all(("scratch", k, None, b) in have for b in _scratch_budgets(done, k, st)):
            continue
        if core is None:
            core_obj, core = _core(name, mesh, mass, seed, st, out, log)
        aug = augment_mesh(core_obj.mesh, k, seed=seed, low=st["range"][0], high=st["range"][1], key=name)
        aobj = augmented_object(core_obj, aug)
        aev = Evaluator(aobj, st["protocol"], threads=st["threads"], robust_k=st["robust_k"])
        for v in todo:
            rec = {**base, "kind": "aug", "index": k, "variant": v, "factors": [float(x) for x in aug.factors],
                   "core": core["record"], **_bootstrap(aev, aobj, core_obj, core, aug, v, seed, st)}
            _keep(rec, new, done, out, log)
        for b in _scratch_budgets(done + new, k, st):
            if ("scratch", k, None, b) not in have:
                _keep({**base, "kind": "scratch", "index": k, "budget": b, **_scratch(aev, b, seed, st)}, new, done, out, log)
                have.add(("scratch", k, None, b))
    return new


def _scratch_budgets(records: list[dict], k: int, st: dict) -> list[int]:
    """The scratch budgets augmentation ``k``'s variants need: the augmentation budget for those
    that search on, the trials (a) spent for the others."""
    from qdgset.pipeline.bootstrap import parse_variant  # lazy: see the module docstring

    out = set()
    for r in records:
        if r["kind"] == "aug" and r["index"] == k and r["variant"] in st["variants"] and "trials" in r:
            out.add(st["aug_budget"] if parse_variant(r["variant"]).search else int(r["trials"]))
    return sorted(out)


def _keep(rec: dict, new: list[dict], done: list[dict], out: Path | None, log) -> None:
    rec = jsonable(rec)
    new.append(rec)
    if out is not None:
        path = out / "runs" / f"{rec['object']}_s{rec['seed']}.jsonl"
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(rec) + "\n")
    if rec["kind"] == "aug" and "trials" in rec:
        t = rec["transfer"]
        log(f"  {rec['object']} s{rec['seed']} aug {rec['index']} D={np.round(rec['factors'], 2).tolist()} {rec['variant']}: "
            f"{t['transferred']}/{t['candidates']} transferred ({t['screened']} screened), {t['transfer_trials']} transfer trials, "
            f"{rec['trials']} trials → {rec['robust']} robust")
    elif rec["kind"] == "scratch":
        log(f"  {rec['object']} s{rec['seed']} aug {rec['index']} scratch: {rec['trials']} trials → {rec['robust']} robust")


def _unit_job(job: tuple) -> list[dict]:
    return run_unit(*job, log=lambda msg: None)


def load_records(out: Path | None, key: str) -> list[dict]:
    """The records ``OUT/runs`` holds that were made with settings ``key`` (the last of duplicates)."""
    if out is None or not (out / "runs").is_dir():
        return []
    recs = []
    for p in sorted((out / "runs").glob("*.jsonl")):
        for line in p.read_text(encoding="utf-8").splitlines():
            try:
                r = json.loads(line)
            except ValueError:
                continue  # a line cut short by a killed run
            if r.get("key") == key:
                recs.append(r)
    return list({(r["object"], r["seed"], r["kind"], r["index"], r.get("variant"), r.get("budget")): r for r in recs}.values())


# ---------------------------------------------------------------------------------------- summary
def _epr(trials: float, robust: float) -> float:
    return float(trials) / float(robust) if robust else math.inf


def pair_runs(records: list[dict], st: dict) -> list[dict]:
    """One row per (object, seed, augmentation, variant): (a) and its scratch run (b)."""
    from qdgset.pipeline.bootstrap import parse_variant  # lazy: see the module docstring

    scratch = {(r["object"], r["seed"], r["index"], r["budget"]): r for r in records if r["kind"] == "scratch"}
    rows = []
    for r in records:
        if r["kind"] != "aug" or r["variant"] not in st["variants"] or "trials" not in r:
            continue
        b = st["aug_budget"] if parse_variant(r["variant"]).search else int(r["trials"])
        s = scratch.get((r["object"], r["seed"], r["index"], b))
        if s is not None:
            rows.append({"object": r["object"], "group": r["group"], "seed": r["seed"], "index": r["index"],
                         "variant": r["variant"], "factors": r["factors"], "a": r, "b": s})
    return rows


def pool(rows: list[dict]) -> dict:
    """Σ over ``rows``: trials, robust voxels and CPU of (a) and (b), trials per robust grasp, the
    gain (b's trials per robust grasp / a's), the transfer's counts and where its poses and trials went."""
    A, B = [r["a"] for r in rows], [r["b"] for r in rows]
    s = lambda xs, k: float(sum(x[k] for x in xs))  # noqa: E731
    epr_a, epr_b = _epr(s(A, "trials"), s(A, "robust")), _epr(s(B, "trials"), s(B, "robust"))
    tr = [a["transfer"] for a in A]
    out = {"runs": len(rows), "trials_a": s(A, "trials"), "trials_b": s(B, "trials"), "robust_a": s(A, "robust"),
           "robust_b": s(B, "robust"), "robust_samples_a": s(A, "robust_samples"), "evals_per_robust_a": epr_a,
           "evals_per_robust_b": epr_b,
           "gain": epr_b / epr_a if math.isfinite(epr_a) and epr_a > 0 else (math.inf if s(A, "robust") else math.nan),
           "cpu_per_robust_a": _epr(s(A, "cpu_s"), s(A, "robust")), "cpu_per_robust_b": _epr(s(B, "cpu_s"), s(B, "robust")),
           "candidates": sum(t["candidates"] for t in tr), "transferred": sum(t["transferred"] for t in tr),
           "screened": sum(t["screened"] for t in tr), "collision_queries": sum(t["collision_queries"] for t in tr),
           "transfer_trials": sum(t["transfer_trials"] for t in tr), "carried_over": sum(t["carried_over"] for t in tr),
           "transfer_success_rate": float(np.mean([t["success"] for t in tr])) if tr else math.nan}
    out["outcomes"] = _sum_outcomes([t["outcomes"] for t in tr])
    out.update(job_figures(rows))
    return out


def job_figures(rows: list[dict]) -> dict:
    """What a ``generate`` job pays with this variant: every core search (once per object and
    seed) plus the (a) runs of its augmentations, trials per robust grasp over both."""
    cores = {(r["object"], r["seed"]): r["a"]["core"] for r in rows}
    core_trials = float(sum(c["trials"] for c in cores.values()))
    core_robust = float(sum(c["robust"] for c in cores.values()))
    trials = core_trials + sum(r["a"]["trials"] for r in rows)
    robust = core_robust + sum(r["a"]["robust"] for r in rows)
    return {"core_trials": core_trials, "core_robust": core_robust, "job_trials_per_robust": _epr(trials, robust)}


def _sum_outcomes(items: list[dict]) -> dict:
    """Σ of nested outcome counts (``poses``/``trials`` per class, ``by_stretch`` per axis and bin)."""
    def add(a: dict, b: dict) -> dict:
        for key, val in b.items():
            if isinstance(val, dict):
                add(a.setdefault(key, {}), val)
            else:
                a[key] = a.get(key, 0) + val
        return a

    total: dict = {}
    for it in items:
        add(total, it)
    return total


def summarise(records: list[dict], st: dict) -> dict:
    """Per variant: per object, per group and over all (:func:`pool`), and the targets' verdict."""
    rows = pair_runs(records, st)
    out: dict = {"variants": {}}
    for v in st["variants"]:
        vr = [r for r in rows if r["variant"] == v]
        if not vr:
            continue
        objects = {o: pool([r for r in vr if r["object"] == o]) for o in dict.fromkeys(r["object"] for r in vr)}
        groups = {g: pool([r for r in vr if r["group"] == g]) for g in dict.fromkeys(r["group"] for r in vr)}
        allp = pool(vr)
        gains = [p["gain"] for p in objects.values()]
        out["variants"][v] = {"objects": objects, "groups": groups, "pooled": allp,
                              "min_object_gain": float(min(gains)) if gains else math.nan,
                              "meets_targets": bool(allp["gain"] >= 1.3 and min(gains) >= 1.0 and allp["robust_a"] >= allp["robust_b"]),
                              "per_augmentation": [{k: r[k] for k in ("object", "seed", "index", "factors")} |
                                                   {"robust_a": r["a"]["robust"], "robust_b": r["b"]["robust"],
                                                    "trials_a": r["a"]["trials"], "trials_b": r["b"]["trials"],
                                                    "outcomes": r["a"]["transfer"]["outcomes"]["poses"]} for r in vr]}
    out["best_variant"] = best_variant(out)
    return out


def best_variant(summary: dict) -> str | None:
    """Among the variants that meet the targets against scratch (pooled gain >= 1.3, no object
    below 1.0, no fewer robust voxels), the one whose job pays fewest trials per robust grasp, core
    searches included (:func:`job_figures`): a stopping variant is cheaper per augmentation trial,
    but a job also pays its cores, and searching on spreads that cost over more grasps (else the
    lowest job cost of all)."""
    vs = summary["variants"]
    ok = [v for v, s in vs.items() if s["meets_targets"]]
    cands = [(vs[v]["pooled"]["job_trials_per_robust"], v) for v in (ok or list(vs))
             if math.isfinite(vs[v]["pooled"]["job_trials_per_robust"])]
    return min(cands)[1] if cands else None


# ---------------------------------------------------------------------------------------- output
def _f(x, fmt="{:.1f}") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "inf" if isinstance(x, float) and x == math.inf else "-"
    return fmt.format(x)


def print_tables(summary: dict, st: dict, console) -> None:
    """The gain table (per object, group and pooled, each variant) and the outcome tables."""
    from rich.table import Table

    from qdgset.pipeline.bootstrap import DEFAULT_VARIANT, variant_name  # lazy: see the module docstring

    default = variant_name(DEFAULT_VARIANT)
    t = Table(title=f"qdgset bench transfer — (a) transferred (+search: then searched to {st['aug_budget']} trials), (b) {st['method']} from "
                    f"scratch with the same trials. Cores {st['core_budget']} trials, {st['augmentations']} augmentations in {st['range']}, "
                    f"seeds {st['seeds']}; * = generate's default")
    for c in ("object", "variant", "runs", "trials a", "robust a", "trials b", "robust b", "trials/robust a", "trials/robust b", "gain",
              "CPU s/robust a", "CPU s/robust b", "screened", "transferred"):
        t.add_column(c, justify="left" if c in ("object", "variant") else "right")
    for v, s in summary["variants"].items():
        blocks = [(o, p) for o, p in s["objects"].items()] + [(f"pooled {g}", p) for g, p in s["groups"].items()]
        blocks.append(("pooled all", s["pooled"]))
        for i, (label, p) in enumerate(blocks):
            t.add_row(label, (v + (" *" if v == default else "")) if i == 0 or label.startswith("pooled all") else "", str(p["runs"]),
                      _f(p["trials_a"], "{:.0f}"), _f(p["robust_a"], "{:.0f}"), _f(p["trials_b"], "{:.0f}"), _f(p["robust_b"], "{:.0f}"),
                      _f(p["evals_per_robust_a"]), _f(p["evals_per_robust_b"]), _f(p["gain"], "{:.2f}"),
                      _f(p["cpu_per_robust_a"], "{:.2f}"), _f(p["cpu_per_robust_b"], "{:.2f}"), str(p["screened"]), str(p["transferred"]))
        t.add_section()
    console.print(t)
    console.print("gain = trials per robust grasp of (b) / of (a): the robust grasps (a) finds for every one (b) finds with the same trials; "
                  "robust = robust voxels (one robust grasp per 1 cm wrist voxel, what a grasp file keeps); screened poses are not simulated "
                  "(their collision queries are in CPU s); targets: pooled gain >= 1.3, no object below 1.0, no fewer robust voxels.",
                  highlight=False)
    for v, s in summary["variants"].items():
        p = s["pooled"]
        console.print(f"{v}: pooled gain {_f(p['gain'], '{:.2f}')}, lowest object {_f(s['min_object_gain'], '{:.2f}')}, robust voxels "
                      f"{p['robust_a']:.0f} vs {p['robust_b']:.0f} → targets {'met' if s['meets_targets'] else 'not met'}; "
                      f"job (cores + augmentations) {_f(p['job_trials_per_robust'])} trials per robust grasp", highlight=False)
    print_outcomes(summary, console)
    if summary.get("best_variant"):
        console.print(f"best variant (fewest job trials per robust grasp, cores included, among those meeting the targets): "
                      f"[bold]{summary['best_variant']}[/]; "
                      f"generate's default: {default}")


def print_outcomes(summary: dict, console) -> None:
    """Where the transferred poses went, pooled per variant: by the core grasp's labels (poses and
    trials) and by the stretch of the grasp's closing and approach axes (poses)."""
    from rich.table import Table

    from qdgset.pipeline.bootstrap import CORE_CLASSES, STRETCH_BINS  # lazy: see the module docstring

    t = Table(title="Where the transferred poses (and their trials) went, pooled over every object, seed and augmentation: "
                    "share of the poses of each row (share of its trials in brackets)")
    for c in ("variant", "core grasp / stretch", "poses", *SHOWN_OUTCOMES):
        t.add_column(c.replace("_", " "), justify="left" if c in ("variant", "core grasp / stretch") else "right")
    for v, s in summary["variants"].items():
        oc = s["pooled"]["outcomes"]
        rows = [(f"core {c}", oc["poses"].get(c, {}), oc["trials"].get(c, {})) for c in CORE_CLASSES]
        rows += [(f"{axis} {b[2]}", oc["by_stretch"][axis].get(b[2], {}), None) for axis in ("closing", "approach") for b in STRETCH_BINS]
        for i, (label, pz, tz) in enumerate(rows):
            n, nt = sum(pz.values()), sum((tz or {}).values())
            if not n:
                continue
            cells = [_f(pz.get(o, 0) / n, "{:.0%}") + ("" if tz is None or not nt else f" ({tz.get(o, 0) / nt:.0%})") for o in SHOWN_OUTCOMES]
            t.add_row(v if i == 0 else "", label, str(n), *cells)
        t.add_section()
    console.print(t)


# ---------------------------------------------------------------------------------------- command
def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    console = Console(width=220)
    if args.across_grippers:
        return _run_across(args, console)
    st = parse_settings(args)
    out = check_output_dir(args.out) if args.out else None
    if (args.resume or args.report_only) and out is None:
        raise ConfigError("--resume and --report-only need --out DIR")
    key = settings_key(st)
    done = load_records(out, key) if (args.resume or args.report_only) else []
    if out is not None and not (args.resume or args.report_only):
        for p in list((out / "runs").glob("*.jsonl")) if (out / "runs").is_dir() else []:
            p.unlink()  # a new bench: the old runs would mix in
    objects = resolve_objects([o.strip() for o in args.objects.split(",") if o.strip()], args.acronym, log=console.print)
    if not objects:
        raise ConfigError("no object available to benchmark")
    t0 = time.perf_counter()
    if not args.report_only:
        done += _run_units(objects, st, done, out, args, console)
    wanted = {o[0] for o in objects}
    records = [r for r in done if r["object"] in wanted and r["seed"] in st["seeds"] and r["index"] < st["augmentations"]]
    summary = summarise(records, st)
    summary["settings"] = {**{k: v for k, v in st.items() if k != "protocol_json"}, "objects": [o[0] for o in objects]}
    summary["elapsed_s"] = time.perf_counter() - t0
    print_tables(summary, st, console)
    for path in ([out / "summary.json"] if out is not None else []) + ([Path(args.json)] if args.json else []):
        path.write_text(json.dumps(jsonable(summary), indent=1))
    console.print(f"total {summary['elapsed_s']:.0f} s")
    return 0


def _run_units(objects, st: dict, done: list[dict], out: Path | None, args, console) -> list[dict]:
    """Run every (object, seed) unit that is not complete, in ``--jobs`` processes."""
    units = [(n, g, mesh, mass, s, st, [r for r in done if r["object"] == n and r["seed"] == s], out)
             for n, g, mesh, mass in objects for s in st["seeds"]]
    new: list[dict] = []
    prog = Progress("qdgset bench transfer", total=len(units), unit="objects x seeds", quiet=args.quiet)

    def log(msg: str) -> None:
        if args.quiet:
            return
        prog.log(msg) if prog.tty else console.print(msg, highlight=False)

    with prog:
        if args.jobs == 1:
            for i, u in enumerate(units):
                new += run_unit(*u, log=log)
                prog.update(completed=i + 1)
        else:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=args.jobs) as pool:
                for i, recs in enumerate(pool.map(_unit_job, units)):
                    new += recs
                    prog.update(completed=i + 1)
    return new


def _run_across(args: argparse.Namespace, console) -> int:
    pairs = parse_pairs(args.across_grippers)
    if args.core_budget < 1:
        raise ConfigError("--core-budget must be at least 1 simulated trial")
    resolved = [(n, mesh, mass) for n, _, mesh, mass in resolve_objects([s.strip() for s in args.objects.split(",") if s.strip()],
                                                                       args.acronym, log=console.print)]
    fig = run_across(resolved, pairs, core_budget=args.core_budget, seed=_seed_list(args)[0], method=args.method,
                     robust_k=args.robust_k, protocol=args.protocol, threads=args.threads, log=console.print)
    print_table(fig, console)
    console.print(f"total {fig['elapsed_s']:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(jsonable(fig), indent=2))
    return 0


def _seed_list(args: argparse.Namespace) -> list[int]:
    from qdgset.bench.search import _parse_seeds  # lazy: see the module docstring

    return _parse_seeds(args.seeds)
