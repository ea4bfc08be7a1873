"""``qdgset bench search``: sample efficiency of every search method on a few objects.

For each object (YCB mug, tennis ball and cracker box from the YCB folder when present, see
:mod:`qdgset.bench.objects`; pybullet_data's mug, the built-in box, or any mesh path given as
``PATH[@MASS_KG]``), method and seed, one search of ``--budget`` simulated trials (re-trials and invalid poses included) on the
same evaluator, archive and re-trial accounting; reported per method and object, mean ± std over
seeds:

- successful voxels and robust voxels (elite holds both shakes and k of k randomised re-trials);
- evaluations per robust voxel (every simulated trial counted) and the reference's count (valid
  first evaluations per robust voxel);
- wall time.

Also the two headline ratios: ``contact-me-scs`` robust voxels over the best baseline sampler's
(per object), and the default method's robust voxels per trial over ``contact-me-scs``'s
(averaged over objects, each object weighted equally). ``--out DIR`` gets ``results.jsonl`` (one
line per run, appended as runs finish, reused by ``--resume``), ``summary.json`` and
``robust_vs_evaluations.png`` (robust voxels against simulated trials, one panel per object).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from qdgset.bench.objects import YCB_KEYS
from qdgset.errors import ConfigError

DEFAULT_OBJECTS = "ycb_mug,ycb_tennis_ball,ycb_cracker_box,pybullet_mug"
BASELINES = ("uniform", "surface-normal", "approach", "antipodal", "polar")
#: The box this bench builds itself (``--objects box``) and its mass (kg).
BOX_EXTENTS, BOX_MASS = (0.04, 0.06, 0.10), 0.15


def _default_methods() -> str:
    from qdgset.search.methods import DEFAULT_METHOD

    ms = ["contact-me-scs", "contact-me-rand", DEFAULT_METHOD, *BASELINES]
    return ",".join(dict.fromkeys(ms))


def register(sub) -> None:
    p = sub.add_parser("search", help="robust voxels per simulated trial of every search method on a few objects")
    p.add_argument("--budget", type=int, default=20_000, help="simulated trials per run, re-trials included (default 20000)")
    p.add_argument("--seeds", default="3", help="a count (3 → seeds 0,1,2) or a comma-separated list (default 3)")
    p.add_argument("--objects", default=DEFAULT_OBJECTS, help=f"comma-separated: {', '.join(YCB_KEYS)}, pybullet_mug, box, or PATH[@MASS_KG] (default {DEFAULT_OBJECTS})")
    p.add_argument("--methods", default=None, help="comma-separated method names (default: contact-me-scs, contact-me-rand, the default method and the five baselines)")
    p.add_argument("--protocol", default="qdg-shake", help="trial protocol (default qdg-shake; qdg-shake-fast for quick runs)")
    p.add_argument("--robust-k", type=int, default=3, help="re-trials that must all hold for a robust voxel (default 3)")
    p.add_argument("--threads", type=int, default=1, help="simulation threads per run (default 1)")
    p.add_argument("--jobs", type=int, default=1, help="runs in parallel processes (default 1)")
    p.add_argument("--out", default=None, help="folder for results.jsonl, summary.json and the PNG")
    p.add_argument("--resume", action="store_true", help="reuse runs already in OUT/results.jsonl with the same settings")
    p.add_argument("--report-only", action="store_true", help="run nothing: summarise the matching runs already in OUT/results.jsonl")
    p.set_defaults(func=run)


def resolve_objects(names: list[str]) -> list[tuple[str, str | None, float]]:
    """(name, mesh path or None for the box, mass; NaN where unknown) of each available object;
    prints what it skips (:func:`qdgset.bench.objects.resolve_objects`)."""
    from qdgset.bench.objects import resolve_objects as resolve

    return resolve(names, builtin=lambda n: (None, BOX_MASS) if n == "box" else None, unknown_mass=float("nan"))


def _prepare(path: str | None, mass: float, name: str):
    from qdgset.objects.prepare import prepare_object

    if path is None:
        import trimesh

        return prepare_object(trimesh.creation.box(extents=list(BOX_EXTENTS)), mass=mass, name=name)
    return prepare_object(path, mass=None if np.isnan(mass) else mass, name=name)


_EVALUATORS: dict = {}


def run_one(obj_name: str, path: str | None, mass: float, method: str, seed: int, budget: int, robust_k: int, threads: int, protocol: str = "qdg-shake") -> dict:
    """One search; a JSON-able record of its figures and its robust-voxel curve."""
    from qdgset.search.methods import build_search
    from qdgset.sim.trial import Evaluator

    key = (obj_name, path, threads, protocol)
    if key not in _EVALUATORS:
        _EVALUATORS.clear()
        _EVALUATORS[key] = Evaluator(_prepare(path, mass, obj_name), protocol, threads=threads, robust_k=robust_k)
    ev = _EVALUATORS[key]
    t0 = time.perf_counter()
    res = build_search(method, ev, budget=budget, seed=seed, robust_k=robust_k).run()
    wall = time.perf_counter() - t0
    st = res.archive.stats()
    c = res.counters
    return {
        "object": obj_name,
        "method": res.method,
        "seed": seed,
        "budget": budget,
        "robust_k": robust_k,
        "protocol": ev.protocol.id,
        "protocol_json": ev.protocol.to_json(),
        "successful": st.successful,
        "robust": st.robust,
        "filled": st.filled,
        "qd_score": st.qd_score,
        "evaluations_total": c.evaluations_total,
        "evaluations_valid_first": c.evaluations_valid_first,
        "dr_retrials": c.dr_retrials,
        "dropped": c.dropped_no_pose + c.dropped_outside + c.dropped_robust_cell,
        "evals_per_robust": c.evaluations_total / st.robust if st.robust else None,
        "valid_first_per_robust": c.evaluations_valid_first / st.robust if st.robust else None,
        "wall_s": wall,
        "curve": [[h.evaluations_total, h.robust, h.successful] for h in res.history],
        "emitters": dict(zip(res.emitter_names, res.emitter_pulls)),
    }


def _parse_seeds(text: str) -> list[int]:
    text = text.strip()
    try:
        if "," not in text:
            n = int(text)
            if n < 1:
                raise ConfigError("--seeds must be a positive count or a list")
            return list(range(n))
        return [int(s) for s in text.split(",") if s.strip()]
    except ValueError as exc:
        raise ConfigError(f"--seeds {text!r}: expected a count or a comma-separated list of integers") from exc


def _mean_std(vals: list[float]) -> tuple[float, float]:
    a = np.asarray([v for v in vals if v is not None], float)
    if len(a) == 0:
        return float("nan"), float("nan")
    return float(a.mean()), float(a.std())


def summarise(records: list[dict], default_method: str, reference: str = "contact-me-scs") -> dict:
    """Per (object, method) means/stds and the two headline ratios."""
    table: dict = {}
    for r in records:
        table.setdefault(r["object"], {}).setdefault(r["method"], []).append(r)
    out: dict = {"per_object": {}, "ratios": {}}
    rpt_gain = []
    for obj, by_m in table.items():
        rows = {}
        for m, rs in by_m.items():
            rob = [r["robust"] for r in rs]
            rows[m] = {
                "runs": len(rs),
                "successful": _mean_std([r["successful"] for r in rs]),
                "robust": _mean_std(rob),
                "evaluations": _mean_std([r["evaluations_total"] for r in rs]),
                "evals_per_robust": _mean_std([r["evaluations_total"] / max(r["robust"], 1e-9) if r["robust"] else None for r in rs]),
                "valid_first_per_robust": _mean_std([r["valid_first_per_robust"] for r in rs]),
                "robust_per_trial": _mean_std([r["robust"] / r["evaluations_total"] for r in rs]),
                "wall_s": _mean_std([r["wall_s"] for r in rs]),
            }
        out["per_object"][obj] = rows
        base = [b for b in BASELINES if b in rows]
        if reference in rows and base:
            best = max(base, key=lambda b: rows[b]["robust"][0])
            rb = rows[best]["robust"][0]
            out["ratios"].setdefault("reference_over_best_baseline", {})[obj] = {
                "best_baseline": best,
                "ratio": rows[reference]["robust"][0] / rb if rb > 0 else float("inf"),
            }
        if reference in rows and default_method in rows and default_method != reference:
            a = rows[default_method]["robust_per_trial"][0]
            b = rows[reference]["robust_per_trial"][0]
            g = a / b if b > 0 else float("inf")
            out["ratios"].setdefault("default_over_reference_per_trial", {})[obj] = g
            rpt_gain.append(g)
    if rpt_gain:
        out["ratios"]["default_over_reference_per_trial_mean"] = float(np.mean(rpt_gain))
        g = np.asarray(rpt_gain, float)
        out["ratios"]["default_over_reference_per_trial_geomean"] = float(np.exp(np.log(g[np.isfinite(g) & (g > 0)]).mean())) if np.any(np.isfinite(g) & (g > 0)) else float("nan")
    return out


def plot(records: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    objs = list(dict.fromkeys(r["object"] for r in records))
    methods = list(dict.fromkeys(r["method"] for r in records))
    fig, axes = plt.subplots(1, len(objs), figsize=(4.6 * len(objs), 4.0), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, obj in zip(axes[0], objs):
        for i, m in enumerate(methods):
            runs = [r for r in records if r["object"] == obj and r["method"] == m]
            if not runs:
                continue
            xmax = max(r["curve"][-1][0] for r in runs if r["curve"])
            grid = np.linspace(0, xmax, 60)
            ys = []
            for r in runs:
                cv = np.asarray(r["curve"], float)
                ys.append(np.interp(grid, np.r_[0.0, cv[:, 0]], np.r_[0.0, cv[:, 1]]))
            ys = np.asarray(ys)
            col = colors[i % len(colors)]
            ax.plot(grid, ys.mean(0), label=m, color=col, lw=2.0 if m.startswith("contact") else 1.3)
            if len(ys) > 1:
                ax.fill_between(grid, ys.min(0), ys.max(0), color=col, alpha=0.15, lw=0)
        ax.set_title(obj)
        ax.set_xlabel("simulated trials (re-trials included)")
        ax.set_ylabel("robust voxels")
        ax.grid(alpha=0.3)
    handles = {}
    for ax in axes[0]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    fig.legend(list(handles.values()), list(handles.keys()), loc="lower center", ncol=min(len(handles), 7), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _print_summary(summary: dict, default_method: str) -> None:
    def ms(v, fmt="{:.0f}"):
        m, s = v
        if np.isnan(m):
            return "-"
        return (fmt + " ± " + fmt).format(m, s)

    for obj, rows in summary["per_object"].items():
        print(f"\n{obj}")
        print(f"  {'method':22s} {'runs':>4s} {'successful':>12s} {'robust':>12s} {'trials/robust':>15s} {'valid1st/robust':>15s} {'wall s':>10s}")
        for m, r in sorted(rows.items(), key=lambda kv: -kv[1]["robust"][0]):
            print(
                f"  {m:22s} {r['runs']:4d} {ms(r['successful']):>12s} {ms(r['robust']):>12s} "
                f"{ms(r['evals_per_robust'], '{:.1f}'):>15s} {ms(r['valid_first_per_robust'], '{:.1f}'):>15s} {ms(r['wall_s']):>10s}"
            )
    rat = summary["ratios"]
    if "reference_over_best_baseline" in rat:
        print("\ncontact-me-scs robust voxels / best baseline's:")
        for obj, v in rat["reference_over_best_baseline"].items():
            print(f"  {obj:22s} {v['ratio']:.2f}  (best baseline: {v['best_baseline']})")
    if "default_over_reference_per_trial" in rat:
        print(f"\n{default_method} robust voxels per trial / contact-me-scs's:")
        for obj, v in rat["default_over_reference_per_trial"].items():
            print(f"  {obj:22s} {v:.2f}")
        print(f"  {'mean over objects':22s} {rat['default_over_reference_per_trial_mean']:.2f}  (geometric mean {rat['default_over_reference_per_trial_geomean']:.2f})")


def _job(args_tuple):
    return run_one(*args_tuple)


def run(args: argparse.Namespace) -> int:
    from qdgset.search.methods import DEFAULT_METHOD, get_method

    if args.budget < 1:
        raise ConfigError("--budget must be at least 1")
    if args.jobs < 1 or args.threads < 1:
        raise ConfigError("--jobs and --threads must be at least 1")
    seeds = _parse_seeds(args.seeds)
    methods = [get_method(m.strip()).name for m in (args.methods or _default_methods()).split(",") if m.strip()]
    objects = resolve_objects([o.strip() for o in args.objects.split(",") if o.strip()])
    if not objects:
        print("no objects to benchmark")
        return 1
    out = Path(args.out) if args.out else None
    done: list[dict] = []
    if args.report_only and out is None:
        raise ConfigError("--report-only needs --out DIR holding results.jsonl")
    if out is not None:
        from qdgset.paths import check_output_dir

        check_output_dir(out)
        log = out / "results.jsonl"
        if (args.resume or args.report_only) and log.exists():
            done = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
        elif log.exists():
            log.unlink()
    from qdgset.sim.protocol import get_protocol

    proto_json = get_protocol(args.protocol).to_json()
    done = [r for r in done if r["budget"] == args.budget and r["robust_k"] == args.robust_k
            and (args.report_only or r.get("protocol_json") == proto_json)]
    done = list({(r["object"], r["method"], r["seed"]): r for r in done}.values())  # the last of duplicates
    have = {(r["object"], r["method"], r["seed"]) for r in done}
    jobs = [
        (name, path, mass, m, s, args.budget, args.robust_k, args.threads, args.protocol)
        for name, path, mass in objects
        for m in methods
        for s in seeds
        if (name, m, s) not in have
    ]
    wanted = {(name, m, s) for name, _, _ in objects for m in methods for s in seeds}
    records = [r for r in done if (r["object"], r["method"], r["seed"]) in wanted]
    if args.report_only:
        jobs = []
    print(f"bench search ({get_protocol(args.protocol).id}): {len(objects)} objects × {len(methods)} methods × {len(seeds)} seeds at {args.budget} trials; {len(jobs)} runs to do")

    from qdgset.progress import Progress

    new_runs: list[dict] = []
    prog = Progress("qdgset bench search", total=len(jobs), unit="runs")

    def record(r: dict) -> None:
        records.append(r)
        new_runs.append(r)
        prog.update(completed=len(new_runs), trials=sum(int(x["evaluations_total"]) for x in new_runs),
                    robust=sum(int(x["robust"]) for x in new_runs))
        print(f"  {r['object']:16s} {r['method']:20s} seed {r['seed']}: {r['robust']:5d} robust, {r['successful']:5d} successful voxels, "
              f"{r['evaluations_total']} trials, {r['wall_s']:.0f} s", flush=True)
        if out is not None:
            with open(out / "results.jsonl", "a") as fh:
                fh.write(json.dumps(r) + "\n")

    with prog:
        if args.jobs == 1:
            for j in jobs:
                record(run_one(*j))
        else:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=args.jobs) as pool:
                for r in pool.map(_job, jobs):
                    record(r)
    summary = summarise(records, DEFAULT_METHOD)
    summary["settings"] = {"protocol": sorted({r.get("protocol", "?") for r in records}) if args.report_only else get_protocol(args.protocol).id, "budget": args.budget, "seeds": seeds, "robust_k": args.robust_k, "methods": methods, "objects": [o[0] for o in objects], "default_method": DEFAULT_METHOD}
    _print_summary(summary, DEFAULT_METHOD)
    if out is not None:
        (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
        plot(records, out / "robust_vs_evaluations.png")
        print(f"\nwrote {out / 'summary.json'} and {out / 'robust_vs_evaluations.png'}")
    return 0
