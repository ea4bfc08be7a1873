"""``qdgset bench transfer --across-grippers A:B``: one gripper's grasps as the start of another's
search, against searching from scratch (docs/grippers.md, "Transfer between grippers").

For each object and each pair ``A:B``:

1. a search with gripper A from scratch of ``--core-budget`` simulated trials;
2. (a) A's success archive mapped onto B (:func:`qdgset.grippers.retarget.map_poses`: pad centres
   aligned, grasps wider than B's opening dropped, poses that cut into the object backed off along
   the approach axis by up to the finger depth B lacks), evaluated once by B's trial and stopped (every
   simulated trial counted, re-trials and invalid poses included);
3. (b) a search with gripper B from scratch whose budget is the trials (a) spent.

Figures: simulated trials per robust voxel of (a) and (b), their ratio (< 1: the transfer needs
fewer trials per robust grasp), the grasps mapped and carried over, and the mean ratio over objects.
A's search is not charged to (a): it is paid once for A's own grasps, as for object transfer.

Imports of the simulator, meshes and files are made inside the functions that need them: ``qdgset``
imports every ``qdgset.bench`` module when it builds its parser (each registers its ``bench``
section), and MuJoCo, trimesh and h5py would add seconds to ``qdgset --help``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from qdgset.errors import ConfigError
from qdgset.sim.protocol import DEFAULT_PROTOCOL


def parse_pairs(text: str) -> list[tuple[str, str]]:
    """``"panda:wsg50,wsg50:panda"`` → [("panda", "wsg50"), ("wsg50", "panda")] (names checked)."""
    from qdgset.grippers.load import load_gripper  # lazy: see the module docstring

    pairs = []
    for item in (s.strip() for s in text.split(",") if s.strip()):
        a, sep, b = item.partition(":")
        if not sep or not a or not b or a == b:
            raise ConfigError(f"--across-grippers {item!r}: expected SOURCE:TARGET of two different grippers, e.g. panda:wsg50")
        load_gripper(a), load_gripper(b)
        pairs.append((a, b))
    if not pairs:
        raise ConfigError("--across-grippers: no pair given (e.g. panda:wsg50,wsg50:panda)")
    return pairs


def _record(result) -> dict:
    c, st = result.counters, result.archive.stats()
    trials, robust = int(c.evaluations_total), int(st.robust)
    return {"trials": trials, "successful": int(st.successful), "robust": robust,
            "evals_per_robust": trials / robust if robust else math.inf, "elapsed_s": float(result.elapsed_s)}


def run_pair(name, mesh, mass, source: str, target: str, *, core_budget: int, seed: int, method: str,
             robust_k: int = 3, protocol: str = DEFAULT_PROTOCOL, threads: int = 1, log=print) -> dict:
    """A's search, then (a) its archive mapped onto B and stopped, and (b) B from scratch."""
    # lazy: see the module docstring
    from qdgset.grippers.load import load_gripper
    from qdgset.grippers.retarget import map_poses
    from qdgset.objects.prepare import prepare_object
    from qdgset.search.methods import build_search
    from qdgset.sim.trial import Evaluator

    ga, gb = load_gripper(source), load_gripper(target)
    obj = prepare_object(mesh, mass=mass, name=name)
    core = build_search(method, Evaluator(obj, protocol, threads=threads, robust_k=robust_k, gripper=ga),
                        budget=core_budget, seed=seed, robust_k=robust_k).run()
    rows = core.elite_rows()
    evb = Evaluator(obj, protocol, threads=threads, robust_k=robust_k, gripper=gb)
    poses, kept = map_poses(core.samples["poses"][rows], ga, gb, obj.mesh, collides=evb.collides)
    rec = {"object": name, "source": ga.name, "target": gb.name, "core": _record(core), "archive": int(len(rows)),
           "mapped": int(len(poses))}
    if len(poses):
        boot = build_search(method, evb, budget=max(1, len(poses) * (1 + robust_k)), seed=seed, robust_k=robust_k,
                            initial_poses=poses, stop_after_initial=True).run()
        a = _record(boot)
        a["carried_over"] = int(np.sum(np.asarray(boot.samples["labels"]["success"])[boot.samples["generation"] == 0]))
    else:
        a = {"trials": 0, "successful": 0, "robust": 0, "evals_per_robust": math.inf, "elapsed_s": 0.0, "carried_over": 0}
    b = _record(build_search(method, evb, budget=max(1, a["trials"]), seed=seed, robust_k=robust_k).run()) if a["trials"] else None
    ratio = (a["evals_per_robust"] / b["evals_per_robust"]
             if b and math.isfinite(a["evals_per_robust"]) and math.isfinite(b["evals_per_robust"]) else math.nan)
    rec.update(bootstrap=a, scratch=b, ratio=ratio)
    log(f"{name} {ga.name}→{gb.name}: {len(rows)} grasps, {len(poses)} mapped, {a['carried_over']} carried over; "
        f"(a) {a['trials']} trials → {a['robust']} robust; (b) {b['trials'] if b else 0} trials → {b['robust'] if b else 0} robust; "
        f"ratio {ratio:.2f}")
    return rec


def run_across(resolved, pairs, *, core_budget: int, seed: int, method: str, robust_k: int = 3,
               protocol: str = DEFAULT_PROTOCOL, threads: int = 1, log=print) -> dict:
    """Every pair on every object of ``resolved`` ((name, mesh, mass) as
    :func:`qdgset.bench.transfer.resolve_objects` gives them), and per pair the mean ratio over
    objects (each weighted equally)."""
    if not resolved:
        raise ConfigError("no object available to benchmark")
    t0 = time.perf_counter()
    runs = [run_pair(n, m, w, a, b, core_budget=core_budget, seed=seed, method=method, robust_k=robust_k,
                     protocol=protocol, threads=threads, log=log)
            for n, m, w in resolved for a, b in pairs]
    average = {}
    for a, b in pairs:
        rs = [r for r in runs if (r["source"], r["target"]) == (a, b) or (r["source"], r["target"]) == _names(a, b)]
        finite = [r["ratio"] for r in rs if math.isfinite(r["ratio"])]
        average[f"{rs[0]['source']}:{rs[0]['target']}" if rs else f"{a}:{b}"] = {
            "objects": len(rs), "finite": len(finite), "mean_ratio": float(np.mean(finite)) if finite else math.nan,
            "fewer": 1.0 - float(np.mean(finite)) if finite else math.nan}
    return {"settings": {"objects": [o[0] for o in resolved], "pairs": [list(p) for p in pairs], "core_budget": core_budget,
                         "seed": seed, "method": method, "robust_k": robust_k, "protocol": protocol},
            "runs": runs, "average": average, "elapsed_s": time.perf_counter() - t0}


def _names(a: str, b: str) -> tuple[str, str]:
    from qdgset.grippers.load import load_gripper  # lazy: see the module docstring

    return load_gripper(a).name, load_gripper(b).name


def print_table(fig: dict, console) -> None:
    from rich.table import Table

    st = fig["settings"]
    t = Table(title=f"qdgset bench transfer --across-grippers: (a) gripper A's archive ({st['method']}, {st['core_budget']} trials) mapped onto B, "
                    f"evaluated once, stopped; (b) B from scratch at (a)'s trials. Seed {st['seed']}")
    for c in ("object", "A→B", "A's grasps", "mapped", "carried over", "trials a", "robust a", "trials b", "robust b",
              "trials/robust a", "trials/robust b", "ratio a/b"):
        t.add_column(c, justify="left" if c in ("object", "A→B") else "right")

    def f(x, fmt="{:.1f}"):
        return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)

    for r in fig["runs"]:
        a, b = r["bootstrap"], r["scratch"] or {}
        t.add_row(r["object"], f"{r['source']}→{r['target']}", str(r["archive"]), str(r["mapped"]), str(a["carried_over"]),
                  str(a["trials"]), str(a["robust"]), str(b.get("trials", 0)), str(b.get("robust", 0)),
                  f(a["evals_per_robust"]), f(b.get("evals_per_robust", math.inf)), f(r["ratio"], "{:.2f}"))
    console.print(t)
    for k, v in fig["average"].items():
        console.print(f"{k}: mean ratio over {v['finite']} of {v['objects']} objects {f(v['mean_ratio'], '{:.2f}')} "
                      f"({f(v['fewer'], '{:.0%}')} fewer trials per robust grasp than scratch)", highlight=False)
