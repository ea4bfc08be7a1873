"""``qdgset bench search``: robust voxels per simulated trial of every search method, judged twice.

For each object, method and seed, one search of the largest ``--budgets`` checkpoint on the same
evaluator, archive and trial accounting (every simulated trial counted: invalid poses and
re-trials included). Every figure is read at each checkpoint from the run's log in evaluation
order, so the methods are compared at the trials they *actually* spent up to it (the record says
``stopped_early`` when a run ended before a checkpoint):

- ``robust``: distinct 1 cm wrist voxels holding a grasp that is robust under the default
  protocol's labels (both shakes and k of k randomised re-trials);
- ``judged``: distinct wrist voxels holding a success that the second engine (PyBullet, same
  protocol, nominal trial) also holds through both shakes; every success of the run is re-judged
  (the count of an outside judge that looks at successes, as the search issue's was);
- ``robust_judged``: distinct wrist voxels holding a robust grasp (own labels) that the second
  engine also holds through both shakes: the robust voxels that survive the other engine;
- ``successful`` voxels, trials spent, wall time (search only) and wall seconds per robust voxel.

Objects (``--objects``, comma-separated): ``ycb`` (the five YCB scans when the YCB folder is
present), ``builtin`` (the built-in default set), ``acronym`` (six objects of the ACRONYM folder, see
:data:`qdgset.bench.objects.ACRONYM_OBJECTS`, when it is present), a single name of either kind (``ycb_mug``,
``builtin:cube_5cm``, ``acronym:Mug_5b0c``: the first ACRONYM file whose name starts so;
:func:`qdgset.bench.objects.bench_objects`),
``pybullet_mug``, ``box``, or ``PATH[@MASS_KG]``. No run is dropped from an average: a run without a
robust voxel counts as 0, and a ratio over a zero is reported as ``inf``.

Headline ratios per checkpoint and object: the default method over the best baseline sampler (the
best by each label set), the default method over ``contact-me-scs``, and wall time per robust voxel
of the default method over the best sampler's; with the minimum and the geometric mean over objects.
``--out DIR`` gets ``results.jsonl`` (one line per run, appended as runs finish, reused by
``--resume``), ``summary.json`` and ``robust_vs_evaluations.png``.

About 520 lines, one job: one bench (the runs, their figures at checkpoints, the second engine's
judgement, the summary, its table and its plot); the objects live in :mod:`qdgset.bench.objects`.

Imports of the simulator, the search, meshes and files are made inside the functions that need
them: ``qdgset`` imports every ``qdgset.bench`` module when it builds its parser (each registers its
``bench`` section), and MuJoCo, trimesh, h5py and matplotlib would add seconds to ``qdgset --help``.
PyBullet (the second engine) is an optional extra.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from qdgset.bench.objects import YCB_KEYS, bench_objects
from qdgset.errors import ConfigError
from qdgset.paths import check_output_dir
from qdgset.progress import Progress
from qdgset.sim.protocol import DEFAULT_PROTOCOL, get_protocol

DEFAULT_OBJECTS = "ycb,builtin,acronym"
DEFAULT_BUDGETS = "8000,30000"
BASELINES = ("uniform", "surface-normal", "approach", "antipodal", "polar")
REFERENCE = "contact-me-scs"
#: The box this bench builds itself (``--objects box``) and its mass (kg).
BOX_EXTENTS, BOX_MASS = (0.04, 0.06, 0.10), 0.15


def _default_methods() -> str:
    from qdgset.search.methods import DEFAULT_METHOD  # lazy: see the module docstring

    return ",".join(dict.fromkeys([DEFAULT_METHOD, REFERENCE, *BASELINES]))


def register(sub) -> None:
    p = sub.add_parser("search", help="robust voxels per simulated trial of every search method, labels judged by both engines")
    p.add_argument("--budgets", default=DEFAULT_BUDGETS, help=f"comma-separated checkpoints in simulated trials, re-trials included; each run spends the largest (default {DEFAULT_BUDGETS})")
    p.add_argument("--budget", type=int, default=None, help="a single checkpoint (same as --budgets N)")
    p.add_argument("--seeds", default="3", help="a count (3 → seeds 0,1,2) or a comma-separated list (default 3)")
    p.add_argument("--objects", default=DEFAULT_OBJECTS, help=f"comma-separated: ycb, builtin, acronym (groups), {', '.join(YCB_KEYS)}, builtin:NAME, acronym:PREFIX, pybullet_mug, box, or PATH[@MASS_KG] (default {DEFAULT_OBJECTS})")
    p.add_argument("--acronym", default=None, help="ACRONYM folder for acronym objects (default: $QDGSET_ACRONYM or the shared folder)")
    p.add_argument("--methods", default=None, help="comma-separated method names (default: the default method, contact-me-scs and the five baselines)")
    p.add_argument("--protocol", default=DEFAULT_PROTOCOL, help=f"trial protocol (default {DEFAULT_PROTOCOL}; qdg-shake-fast for quick runs)")
    p.add_argument("--judge", choices=("pybullet", "none"), default="pybullet", help="re-judge every success with this engine (default pybullet)")
    p.add_argument("--robust-k", type=int, default=3, help="re-trials that must all hold for a robust voxel (default 3)")
    p.add_argument("--threads", type=int, default=1, help="simulation threads per run (default 1)")
    p.add_argument("--gripper", default="panda", help="gripper: panda, wsg50 or a spec file (default panda)")
    p.add_argument("--jobs", type=int, default=1, help="runs in parallel processes (default 1)")
    p.add_argument("--out", default=None, help="folder for results.jsonl, summary.json and the PNG")
    p.add_argument("--resume", action="store_true", help="reuse runs already in OUT/results.jsonl with the same settings")
    p.add_argument("--report-only", action="store_true", help="run nothing: summarise the matching runs already in OUT/results.jsonl")
    p.set_defaults(func=run)


def resolve_objects(names: list[str], acronym: str | None = None, log=print) -> list[tuple[str, object, float]]:
    """(name, mesh path / trimesh / None for the box, mass; NaN where unknown) of each available
    object, groups expanded (:func:`qdgset.bench.objects.bench_objects`); prints what it skips."""
    return bench_objects(names, acronym=acronym, builtin=lambda n: (None, BOX_MASS) if n == "box" else None, log=log)


def _prepare(mesh, mass: float, name: str):
    from qdgset.objects.prepare import prepare_object  # lazy: see the module docstring

    if mesh is None:
        import trimesh

        mesh = trimesh.creation.box(extents=list(BOX_EXTENTS))
    return prepare_object(mesh, mass=None if np.isnan(mass) else mass, name=name)


def checkpoint_figures(res, budgets: list[int], judged: np.ndarray | None, robust_judged: np.ndarray | None = None) -> list[dict]:
    """Figures of a finished search at each checkpoint (see the module docstring).

    ``judged`` (n_samples,) bool: the second engine held the row through both shakes (rows that
    are not successes are False); ``robust_judged`` the same for robust rows; None when nothing was
    re-judged.
    """
    s = res.samples
    lab = s["labels"]
    cum = np.cumsum(s["trials"])
    cells = res.archive.index_of(s["poses"][:, :3, 3])
    hist_trials = np.array([h.evaluations_total for h in res.history], float)
    hist_wall = np.array([h.elapsed_s for h in res.history], float)
    rob = lab["robust"] == 1
    suc = lab["success"] == 1
    out = []
    for b in budgets:
        m = cum <= b
        spent = int(cum[m][-1]) if m.any() else 0
        g = int(np.searchsorted(hist_trials, spent)) if len(hist_trials) else 0
        wall = float(hist_wall[min(g, len(hist_wall) - 1)]) if len(hist_wall) else 0.0
        robust = int(len(np.unique(cells[m & rob])))
        row = {
            "budget": int(b),
            "trials": spent,
            "stopped_early": bool(spent < b and int(cum[-1] if len(cum) else 0) < b),
            "robust": robust,
            "successful": int(len(np.unique(cells[m & suc]))),
            "judged": None if judged is None else int(len(np.unique(cells[m & judged]))),
            "robust_judged": None if robust_judged is None else int(len(np.unique(cells[m & robust_judged]))),
            "wall_s": wall,
            "wall_per_robust": wall / robust if robust else None,
        }
        out.append(row)
    return out


def first_judged(judge, poses: np.ndarray, cells: np.ndarray, success: np.ndarray, seed: int) -> tuple[np.ndarray, int]:
    """For each wrist voxel, the earliest success (in log order) that ``judge``'s nominal trial holds
    through both shakes; (n,) bool marking those rows, and the judge trials run.

    Exact for counting judged voxels at any checkpoint: a voxel's successes are judged one at a
    time, oldest first (one per voxel per batched round), until one holds, so every earlier
    success of that voxel was judged and dropped.
    """
    judged = np.zeros(len(poses), bool)
    pending = np.flatnonzero(success & (cells >= 0))
    ran = 0
    while len(pending):
        _, first = np.unique(cells[pending], return_index=True)
        idx = pending[np.sort(first)]
        held = np.asarray(judge.evaluate(poses[idx], seed=seed, dr_trials=0).fitness) == 2
        ran += len(idx)
        judged[idx[held]] = True
        rest = np.setdiff1d(pending, idx)
        pending = rest[~np.isin(cells[rest], cells[idx[held]])]
    return judged, ran


_EVALUATORS: dict = {}


def _evaluator(key, mesh, mass, name, protocol, threads, robust_k, engine="mujoco", gripper=None):
    if key + (engine,) not in _EVALUATORS:
        for k in [k for k in _EVALUATORS if k[:-1] != key]:
            del _EVALUATORS[k]
        obj = next((e.obj for k, e in _EVALUATORS.items() if k[:-1] == key), None) or _prepare(mesh, mass, name)
        if engine == "mujoco":
            from qdgset.sim.engines import make_engine  # lazy: see the module docstring

            _EVALUATORS[key + (engine,)] = make_engine(obj, gripper, protocol, threads=threads, robust_k=robust_k)
        else:
            from qdgset.sim.pybullet_engine import PyBulletEvaluator  # here: PyBullet is an optional extra

            _EVALUATORS[key + (engine,)] = PyBulletEvaluator(obj, protocol, robust_k=robust_k, gripper=gripper)
    return _EVALUATORS[key + (engine,)]


def run_one(obj_name: str, mesh, mass: float, method: str, seed: int, budgets: list[int], robust_k: int, threads: int,
            protocol: str = DEFAULT_PROTOCOL, judge: str = "pybullet", gripper: str = "panda") -> dict:
    """One search of ``max(budgets)`` trials with ``gripper``, its successes re-judged; a JSON-able record."""
    # lazy: every bench module loads when `qdgset` builds its parser (see the module docstring)
    from qdgset.dataset.runrecord import search_record
    from qdgset.search.methods import build_search

    key = (obj_name, str(mesh) if not hasattr(mesh, "vertices") else obj_name, threads, protocol, robust_k, gripper)
    ev = _evaluator(key, mesh, mass, obj_name, protocol, threads, robust_k, gripper=gripper)
    t0 = time.perf_counter()
    res = build_search(method, ev, budget=max(budgets), seed=seed, robust_k=robust_k).run()
    wall = time.perf_counter() - t0
    judged = robust_judged = None
    judge_s = 0.0
    judge_trials = 0
    if judge != "none":
        pb = _evaluator(key, mesh, mass, obj_name, protocol, threads, robust_k, engine=judge, gripper=gripper)
        t1 = time.perf_counter()
        poses = res.samples["poses"]
        cells = res.archive.index_of(poses[:, :3, 3])
        judged, judge_trials = first_judged(pb, poses, cells, res.samples["labels"]["success"] == 1, seed)
        # robust rows: those already held above, then the oldest robust row of each other voxel
        rob = res.samples["labels"]["robust"] == 1
        held = judged & rob
        extra, more = first_judged(pb, poses, cells, rob & ~np.isin(cells, cells[held]), seed)
        robust_judged = held | extra
        judge_trials += more
        judge_s = time.perf_counter() - t1
    st = res.archive.stats()
    c = res.counters
    return {
        "object": obj_name,
        "method": res.method,
        "seed": seed,
        "budgets": list(budgets),
        "robust_k": robust_k,
        "gripper": gripper,
        "protocol": ev.protocol.id,
        "judge": judge,
        "checkpoints": checkpoint_figures(res, budgets, judged, robust_judged),
        "successful": st.successful,
        "robust": st.robust,
        "dr_retrials": c.dr_retrials,
        "dropped": c.dropped_no_pose + c.dropped_outside + c.dropped_robust_cell,
        "wall_s": wall,
        "judge_s": judge_s,
        "judge_trials": judge_trials if judge != "none" else 0,
        "curve": [[h.evaluations_total, h.robust, h.successful] for h in res.history],
        # the search's run record, as a grasp file of it would carry (docs/file-format.md)
        "run": search_record(res, ev.gripper, elapsed_s=wall, budget=max(budgets), keep="all",
                             decomposition=ev.obj.decomposition).attrs(),
    }


def _parse_ints(text: str, what: str) -> list[int]:
    try:
        vals = [int(s) for s in text.split(",") if s.strip()]
    except ValueError as exc:
        raise ConfigError(f"{what} {text!r}: expected comma-separated integers") from exc
    if not vals or min(vals) < 1:
        raise ConfigError(f"{what} {text!r}: expected positive integers")
    return sorted(set(vals))


def _parse_seeds(text: str) -> list[int]:
    """``--seeds``: a count N (seeds 0..N-1) or a comma-separated list of seeds (``0,`` = seed 0)."""
    text = text.strip()
    try:
        vals = [int(s) for s in text.split(",") if s.strip()]
    except ValueError as exc:
        raise ConfigError(f"--seeds {text!r}: expected a count or a comma-separated list of integers") from exc
    if "," in text:
        if not vals or min(vals) < 0:
            raise ConfigError(f"--seeds {text!r}: expected a list of seeds ≥ 0")
        return vals
    if not vals or vals[0] < 1:
        raise ConfigError(f"--seeds {text!r}: a count must be at least 1 (seed 0 alone is the list '0,')")
    return list(range(vals[0]))


def _mean_std(vals: list) -> tuple[float, float]:
    a = np.asarray([v for v in vals if v is not None], float)
    if len(a) == 0:
        return float("nan"), float("nan")
    return float(a.mean()), float(a.std())


def _ratio(a: float, b: float) -> float:
    if b > 0:
        return a / b
    return float("inf") if a > 0 else float("nan")


def _gmean(vals: list[float]) -> float:
    v = np.asarray([x for x in vals if np.isfinite(x) and x > 0], float)
    return float(np.exp(np.log(v).mean())) if len(v) else float("nan")


def summarise(records: list[dict], default_method: str, reference: str = REFERENCE) -> dict:
    """Per checkpoint, object and method: mean ± std over seeds; and the headline ratios."""
    out: dict = {}
    budgets = sorted({cp["budget"] for r in records for cp in r["checkpoints"]})
    for b in budgets:
        table: dict = {}
        for r in records:
            cp = next((c for c in r["checkpoints"] if c["budget"] == b), None)
            if cp is not None:
                table.setdefault(r["object"], {}).setdefault(r["method"], []).append(cp)
        per_obj: dict = {}
        ratios: dict = {}
        for obj, by_m in table.items():
            rows = {}
            for m, cps in by_m.items():
                rows[m] = {
                    "runs": len(cps),
                    "stopped_early": sum(bool(c["stopped_early"]) for c in cps),
                    "trials": _mean_std([c["trials"] for c in cps]),
                    "robust": _mean_std([c["robust"] for c in cps]),
                    "judged": _mean_std([c["judged"] for c in cps]),
                    "robust_judged": _mean_std([c.get("robust_judged") for c in cps]),
                    "successful": _mean_std([c["successful"] for c in cps]),
                    "wall_s": _mean_std([c["wall_s"] for c in cps]),
                    # per-voxel wall time of the pooled runs (a run without a robust voxel adds its time, not a division by 0)
                    "wall_per_robust": sum(c["wall_s"] for c in cps) / max(sum(c["robust"] for c in cps), 1e-12),
                }
            per_obj[obj] = rows
            base = [x for x in BASELINES if x in rows]
            if default_method in rows and base:
                d = rows[default_method]
                best = max(base, key=lambda x: rows[x]["robust"][0])
                jbest = max(base, key=lambda x: np.nan_to_num(rows[x]["judged"][0], nan=-1))
                ratios.setdefault("default_over_best_baseline", {})[obj] = {"best": best, "ratio": _ratio(d["robust"][0], rows[best]["robust"][0])}
                if not np.isnan(d["judged"][0]):
                    ratios.setdefault("default_over_best_baseline_judged", {})[obj] = {"best": jbest, "ratio": _ratio(d["judged"][0], rows[jbest]["judged"][0])}
                if not np.isnan(d["robust_judged"][0]):
                    rjbest = max(base, key=lambda x: np.nan_to_num(rows[x]["robust_judged"][0], nan=-1))
                    ratios.setdefault("default_over_best_baseline_robust_judged", {})[obj] = {
                        "best": rjbest, "ratio": _ratio(d["robust_judged"][0], rows[rjbest]["robust_judged"][0])}
                ratios.setdefault("wall_per_robust_default_over_best", {})[obj] = _ratio(d["wall_per_robust"], rows[best]["wall_per_robust"])
            if default_method in rows and reference in rows and default_method != reference:
                ratios.setdefault("default_over_reference", {})[obj] = _ratio(rows[default_method]["robust"][0], rows[reference]["robust"][0])
                if not np.isnan(rows[default_method]["judged"][0]):
                    ratios.setdefault("default_over_reference_judged", {})[obj] = _ratio(rows[default_method]["judged"][0], rows[reference]["judged"][0])
        agg = {}
        for k, v in ratios.items():
            vals = [x["ratio"] if isinstance(x, dict) else x for x in v.values()]
            fin = [x for x in vals if not np.isnan(x)]  # 0/0 (neither found one) has no ratio
            agg[k] = {"min": float(np.min(fin)) if fin else float("nan"), "max": float(np.max(fin)) if fin else float("nan"),
                      "geomean": _gmean(vals), "objects": len(vals)}
        out[str(b)] = {"per_object": per_obj, "ratios": ratios, "aggregate": agg}
    return out


def plot(records: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    objs = list(dict.fromkeys(r["object"] for r in records))
    methods = list(dict.fromkeys(r["method"] for r in records))
    cols = min(len(objs), 5)
    rows_n = int(np.ceil(len(objs) / cols))
    fig, axes = plt.subplots(rows_n, cols, figsize=(4.0 * cols, 3.4 * rows_n + 0.6), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax in axes.flat[len(objs):]:
        ax.axis("off")
    for ax, obj in zip(axes.flat, objs):
        for i, m in enumerate(methods):
            runs = [r for r in records if r["object"] == obj and r["method"] == m and r["curve"]]
            if not runs:
                continue
            xmax = max(r["curve"][-1][0] for r in runs)
            grid = np.linspace(0, xmax, 60)
            ys = np.asarray([np.interp(grid, np.r_[0.0, np.asarray(r["curve"], float)[:, 0]], np.r_[0.0, np.asarray(r["curve"], float)[:, 1]]) for r in runs])
            col = colors[i % len(colors)]
            ax.plot(grid, ys.mean(0), label=m, color=col, lw=2.0 if i == 0 else 1.2)
            if len(ys) > 1:
                ax.fill_between(grid, ys.min(0), ys.max(0), color=col, alpha=0.15, lw=0)
        ax.set_title(obj, fontsize=9)
        ax.set_xlabel("simulated trials", fontsize=8)
        ax.set_ylabel("robust voxels", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    handles = {}
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    fig.legend(list(handles.values()), list(handles.keys()), loc="lower center", ncol=min(len(handles), 7), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.6 / (3.4 * rows_n + 0.6), 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _ms(v, fmt="{:.0f}") -> str:
    m, s = v
    if m is None or np.isnan(m):
        return "-"
    return (fmt + "±" + fmt).format(m, s)


def _print_summary(summary: dict, default_method: str) -> None:
    for b, part in summary.items():
        print(f"\n=== at {int(b)} simulated trials ===")
        for obj, rows in part["per_object"].items():
            print(f"\n{obj}")
            print(f"  {'method':20s} {'runs':>4s} {'trials':>12s} {'robust':>11s} {'per 1k':>7s} {'judged':>11s} {'rob+judged':>11s} {'successful':>11s} {'s/robust':>9s}")
            for m, r in sorted(rows.items(), key=lambda kv: -kv[1]["robust"][0]):
                early = f" ({r['stopped_early']} stopped early)" if r["stopped_early"] else ""
                wpr = r["wall_per_robust"]
                per_k = 1000.0 * r["robust"][0] / r["trials"][0] if r["trials"][0] else 0.0  # robust voxels per 1,000 trials spent
                print(f"  {m:20s} {r['runs']:4d} {_ms(r['trials']):>12s} {_ms(r['robust']):>11s} {per_k:7.1f} {_ms(r['judged']):>11s} {_ms(r['robust_judged']):>11s} "
                      f"{_ms(r['successful']):>11s} {wpr if wpr < 1e9 else float('inf'):9.2f}{early}")
        rat = part["ratios"]
        titles = {
            "default_over_best_baseline": f"{default_method} robust voxels / best baseline's (own labels)",
            "default_over_best_baseline_judged": f"{default_method} judged voxels / best baseline's (second engine)",
            "default_over_best_baseline_robust_judged": f"{default_method} robust voxels the second engine also holds / best baseline's",
            "default_over_reference": f"{default_method} robust voxels / {REFERENCE}'s",
            "default_over_reference_judged": f"{default_method} judged voxels / {REFERENCE}'s",
            "wall_per_robust_default_over_best": f"{default_method} wall s per robust voxel / best baseline's (< 1 is faster)",
        }
        print()
        for key, title in titles.items():
            if key not in rat:
                continue
            vals = " ".join(
                f"{o}={(v['ratio'] if isinstance(v, dict) else v):.2f}" + (f"[{v['best']}]" if isinstance(v, dict) else "")
                for o, v in rat[key].items()
            )
            a = part["aggregate"][key]
            print(f"{title}: min {a['min']:.2f}, geomean {a['geomean']:.2f} over {a['objects']} objects\n    {vals}")


def _job(args_tuple):
    return run_one(*args_tuple)


def run(args: argparse.Namespace) -> int:
    # lazy: see the module docstring
    from qdgset.grippers.hand import canonical_any_gripper, load_any_gripper
    from qdgset.search.methods import DEFAULT_METHOD
    from qdgset.sim.engines import engine_protocol, is_hand

    budgets, seeds, methods = _parse_settings(args)
    objects = resolve_objects([o.strip() for o in args.objects.split(",") if o.strip()], args.acronym)
    if not objects:
        print("no objects to benchmark")
        return 1
    out = Path(args.out) if args.out else None
    done = _load_results(args, out)
    spec = load_any_gripper(args.gripper)
    proto = engine_protocol(args.protocol, spec)
    if is_hand(spec) and args.judge != "none":
        raise ConfigError(f"--gripper {args.gripper} is a hand: the PyBullet judge takes parallel-jaw grippers only (use --judge none)")
    gripper = canonical_any_gripper(args.gripper)  # a built-in by its name, a spec file by its path, as records store it
    done = _reusable(done, args, budgets, gripper, proto)
    have = {(r["object"], r["method"], r["seed"]) for r in done}
    jobs = [
        (name, mesh, mass, m, s, budgets, args.robust_k, args.threads, args.protocol, args.judge, gripper)
        for name, mesh, mass in objects
        for m in methods
        for s in seeds
        if (name, m, s) not in have
    ]
    wanted = {(name, m, s) for name, _, _ in objects for m in methods for s in seeds}
    records = [r for r in done if (r["object"], r["method"], r["seed"]) in wanted]
    if args.report_only:
        jobs = []
    print(f"bench search ({proto.id}, gripper {spec.name}, judge {args.judge}): {len(objects)} objects × {len(methods)} methods × {len(seeds)} seeds, "
          f"checkpoints {', '.join(map(str, budgets))} trials; {len(jobs)} runs to do")
    _run_jobs(jobs, records, args.jobs, out)
    summary = summarise(records, DEFAULT_METHOD)
    _print_summary(summary, DEFAULT_METHOD)
    summary["settings"] = {"protocol": sorted({r.get("protocol", "?") for r in records}) if args.report_only else proto.id,
                           "budgets": budgets, "seeds": seeds, "robust_k": args.robust_k, "methods": methods, "judge": args.judge,
                           "gripper": gripper,
                           "objects": [o[0] for o in objects], "default_method": DEFAULT_METHOD}
    if out is not None:
        (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
        plot(records, out / "robust_vs_evaluations.png")
        print(f"\nwrote {out / 'summary.json'} and {out / 'robust_vs_evaluations.png'}")
    return 0


def _parse_settings(args: argparse.Namespace) -> tuple[list[int], list[int], list[str]]:
    """(budgets, seeds, method names) of the command line, checked before any run."""
    from qdgset.search.methods import get_method  # lazy: see the module docstring

    budgets = [args.budget] if args.budget is not None else _parse_ints(args.budgets, "--budgets")
    if min(budgets) < 1:
        raise ConfigError("--budget must be at least 1")
    if args.jobs < 1 or args.threads < 1:
        raise ConfigError("--jobs and --threads must be at least 1")
    seeds = _parse_seeds(args.seeds)
    methods = [get_method(m.strip()).name for m in (args.methods or _default_methods()).split(",") if m.strip()]
    if args.judge == "pybullet":
        import importlib.util

        if importlib.util.find_spec("pybullet") is None:
            raise ConfigError("--judge pybullet needs pybullet installed (pip install qdgset[pybullet]); or pass --judge none")
    return budgets, seeds, methods


def _load_results(args: argparse.Namespace, out: Path | None) -> list[dict]:
    """The runs of ``OUT/results.jsonl`` to reuse (``--resume``, ``--report-only``); without them
    an old log is removed, as this run writes a new one."""
    if args.report_only and out is None:
        raise ConfigError("--report-only needs --out DIR holding results.jsonl")
    if out is None:
        return []
    check_output_dir(out)
    log = out / "results.jsonl"
    if (args.resume or args.report_only) and log.exists():
        return [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    if log.exists():
        log.unlink()
    return []


def _reusable(done: list[dict], args: argparse.Namespace, budgets: list[int], gripper: str, proto) -> list[dict]:
    """The logged runs made with this run's settings, the last of duplicates."""
    done = [r for r in done if "checkpoints" in r and r["budgets"] == budgets and r["robust_k"] == args.robust_k
            and r.get("judge") == args.judge and r.get("gripper", "panda") == gripper
            and (args.report_only or r.get("run", {}).get("protocol_settings") == proto.to_json())]
    return list({(r["object"], r["method"], r["seed"]): r for r in done}.values())  # the last of duplicates


def _run_jobs(jobs: list[tuple], records: list[dict], workers: int, out: Path | None) -> None:
    """Run ``jobs`` (in ``workers`` processes when more than one), appending each record to
    ``records`` and to ``OUT/results.jsonl`` as it finishes, with a line and a progress display."""
    new_runs: list[dict] = []
    prog = Progress("qdgset bench search", total=len(jobs), unit="runs")

    def record(r: dict) -> None:
        records.append(r)
        new_runs.append(r)
        prog.update(completed=len(new_runs), trials=sum(int(x["run"]["evaluations_total"]) for x in new_runs),
                    robust=sum(int(x["robust"]) for x in new_runs))
        last = r["checkpoints"][-1]
        judged = "" if last["judged"] is None else f", {last['judged']:5d} judged"
        print(f"  {r['object']:16s} {r['method']:20s} seed {r['seed']}: {last['robust']:5d} robust{judged}, {last['successful']:5d} successful voxels, "
              f"{last['trials']} trials, {r['wall_s']:.0f} s (+{r['judge_s']:.0f} s judging)", flush=True)
        if out is not None:
            with open(out / "results.jsonl", "a") as fh:
                fh.write(json.dumps(r) + "\n")

    with prog:
        if workers == 1:
            for j in jobs:
                record(run_one(*j))
        else:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=workers) as pool:
                for r in pool.map(_job, jobs):
                    record(r)
