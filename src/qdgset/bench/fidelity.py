"""``qdgset bench fidelity``: how our labels compare with ACRONYM's FleX labels, across engines and timesteps.

For every ACRONYM grasp file in a folder (``grasps/*.h5`` plus the meshes they name, ACRONYM's own
layout; default ``../shared/acronym`` beside the checkout, or ``--acronym DIR``), each asked protocol
judges the file's grasps (all, or ``--sample N`` per object drawn with ``--seed``) and we report, per
object and pooled over objects (counts added):

- ``success`` and ``robust`` against ACRONYM's ``object_in_gripper``: confusion counts (tp, fp, fn,
  tn), agreement, Cohen's kappa, precision, recall (:mod:`qdgset.sim.metrics`);
- MuJoCo against PyBullet on the same poses (``--engines mujoco,pybullet``);
- each protocol against itself at half the timestep (``--half-dt``).

The FleX trial is a single nominal trial, so the comparison uses our nominal trial too (``--dr 0``:
``robust`` = the trial's hold criterion on the unperturbed pose); ``--dr K`` adds re-trials.
Masses and friction are the files' own (ACRONYM: density 150 kg/m³, friction 1.0).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qdgset.errors import ConfigError


def register(sub) -> None:
    p = sub.add_parser("fidelity", help="labels against ACRONYM's FleX labels, MuJoCo vs PyBullet, and against half the timestep")
    p.add_argument("--acronym", default=None, help="ACRONYM folder (grasps/*.h5 + meshes/); default ../shared/acronym")
    p.add_argument("--protocols", default=None, help="comma-separated protocols (default: the default protocol and qdg-shake@1)")
    p.add_argument("--engines", default="mujoco", help="comma-separated: mujoco, pybullet (default mujoco)")
    p.add_argument("--sample", type=int, default=200, help="grasps per object, 0 = all (default 200)")
    p.add_argument("--objects", default=None, help="comma-separated substrings of file names to keep")
    p.add_argument("--half-dt", action="store_true", help="also run each protocol at half its timestep (MuJoCo)")
    p.add_argument("--dr", type=int, default=0, help="randomised re-trials per success (default 0: the nominal trial, as FleX's)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--per-object", action="store_true", help="print one row per object too")
    p.add_argument("--json", default=None, help="also write every figure to this JSON file")
    p.set_defaults(func=run)


def default_acronym_dir() -> Path:
    """``$QDGSET_ACRONYM`` or ``shared/acronym`` beside the checkout (:func:`qdgset.bench.objects.acronym_dir`)."""
    from qdgset.bench.objects import acronym_dir

    return acronym_dir()


@dataclass
class AcronymCase:
    """One ACRONYM object: the prepared object (mesh scaled to metres), grasps and FleX labels."""

    name: str
    category: str
    obj: object  # PreparedObject
    transforms: np.ndarray
    flex: np.ndarray  # bool, object_in_gripper
    index: np.ndarray  # rows of the file that were kept


def load_cases(root: str | os.PathLike, *, sample: int = 0, seed: int = 0, only: list[str] | None = None,
               log=print) -> list[AcronymCase]:
    """Read every grasp file under ``root/grasps`` and prepare its object (CoACD results are cached)."""
    from qdgset.bench.objects import acronym_mesh
    from qdgset.dataset.acronym import read_acronym_file
    from qdgset.objects.prepare import prepare_object

    root = Path(root)
    files = sorted((root / "grasps").glob("*.h5"))
    if not files:
        raise ConfigError(f"{root}: no ACRONYM grasp files under grasps/ (pass --acronym DIR)")
    if only:
        files = [f for f in files if any(s in f.name for s in only)]
    cases = []
    for f in files:
        a = read_acronym_file(f)
        mesh = acronym_mesh(a, root)
        t0 = time.perf_counter()
        obj = prepare_object(mesh, mass=a.mass if np.isfinite(a.mass) else None,
                             friction=a.friction if np.isfinite(a.friction) else 1.0, name=f.stem)
        dt = time.perf_counter() - t0
        if dt > 2:
            log(f"prepared {f.stem}: {len(obj.parts)} parts in {dt:.0f} s")
        n = len(a.transforms)
        idx = np.arange(n)
        if sample and sample < n:
            rng = np.random.default_rng([seed, len(cases)])
            idx = np.sort(rng.choice(n, sample, replace=False))
        cases.append(AcronymCase(f.stem, f.stem.split("_")[0], obj, a.transforms[idx], a.object_in_gripper[idx] > 0.5, idx))
    return cases


def half_dt(protocol):
    """The same protocol at half its timestep (the reference for timestep dependence)."""
    from qdgset.sim.protocol import get_protocol

    p = get_protocol(protocol)
    return p.with_(name=f"{p.name}-halfdt", timestep=p.timestep / 2)


def _labels(res) -> dict:
    return {"valid": res.valid.astype(bool), "success": res.success.astype(bool), "robust": res.robust.astype(bool)}


def evaluate_case(case: AcronymCase, protocol, engine: str, *, dr: int, seed: int, threads: int):
    """TrialResults of ``case``'s grasps under ``protocol`` on ``engine`` and the seconds it took."""
    t0 = time.perf_counter()
    if engine == "mujoco":
        from qdgset.sim.trial import Evaluator

        res = Evaluator(case.obj, protocol, threads=threads).evaluate(case.transforms, seed=seed, dr_trials=dr)
    elif engine == "pybullet":
        from qdgset.sim.pybullet_engine import PyBulletEvaluator

        with PyBulletEvaluator(case.obj, protocol) as ev:
            res = ev.evaluate(case.transforms, seed=seed, dr_trials=dr)
    else:
        raise ConfigError(f"unknown engine {engine!r}; known: mujoco, pybullet")
    return res, time.perf_counter() - t0


def run_bench(cases: list[AcronymCase], protocols: list, engines: list[str], *, half: bool, dr: int, seed: int,
              threads: int, progress=None) -> dict:
    """Every figure of the bench (see the module docstring), as a JSON-ready dict."""
    from qdgset.sim.metrics import confusion, pool
    from qdgset.sim.protocol import get_protocol

    out: dict = {"objects": [c.name for c in cases], "runs": {}, "engines": {}, "half_dt": {}, "by_clearance": {}}
    results: dict = {}
    nearer: dict = {}  # per object: the nearer open finger's distance to the object (m)
    for p in protocols:
        p = get_protocol(p)
        runs = [(p, e) for e in engines] + ([(half_dt(p), "mujoco")] if half else [])
        for pp, eng in runs:
            key = f"{pp.id}/{eng}"
            per = {}
            for c in cases:
                res, dt = evaluate_case(c, pp, eng, dr=dr, seed=seed, threads=threads)
                lab = _labels(res)
                results[(key, c.name)] = lab
                per[c.name] = {
                    "success": confusion(lab["success"], c.flex),
                    "robust": confusion(lab["robust"], c.flex),
                    "valid_rate": float(lab["valid"].mean()),
                    "seconds": dt,
                    "steps_per_grasp": float(res.steps.mean()),
                    "category": c.category,
                }
                if progress:
                    progress(f"{key} {c.name}: robust kappa {per[c.name]['robust']['kappa']:.2f} ({dt:.0f} s)")
            if eng == "mujoco" and pp.id == p.id:
                out["by_clearance"][key] = _by_clearance(cases, {c.name: results[(key, c.name)]["robust"] for c in cases},
                                                         nearer, p)
            out["runs"][key] = {
                "per_object": per,
                "pooled": {k: pool([v[k] for v in per.values()]) for k in ("success", "robust")},
                "seconds": sum(v["seconds"] for v in per.values()),
            }
        if "pybullet" in engines and "mujoco" in engines:
            a, b = f"{p.id}/mujoco", f"{p.id}/pybullet"
            out["engines"][p.id] = {
                k: pool([confusion(results[(b, c.name)][k], results[(a, c.name)][k]) for c in cases])
                for k in ("valid", "success", "robust")
            }
        if half:
            a, b = f"{p.id}/mujoco", f"{half_dt(p).id}/mujoco"
            out["half_dt"][p.id] = {
                k: pool([confusion(results[(b, c.name)][k], results[(a, c.name)][k]) for c in cases])
                for k in ("valid", "success", "robust")
            }
    return out


#: Bins (m) of the nearer open finger's start distance for ``by_clearance``.
CLEARANCE_BINS = (0.0, 0.002, 0.005, 0.01, 0.02, np.inf)


def _by_clearance(cases, robust: dict, nearer: dict, protocol) -> list[dict]:
    """FleX's positive rate and ours (robust) by how near the nearer open finger starts to the
    object, over the poses that do not cut into it (docs/protocols.md, where FleX disagrees)."""
    from qdgset.sim.trial import Evaluator

    flex, ours, dist = [], [], []
    for c in cases:
        if c.name not in nearer:
            nearer[c.name] = Evaluator(c.obj, protocol).finger_clearance(c.transforms).min(axis=1)
        flex.append(c.flex)
        ours.append(robust[c.name])
        dist.append(nearer[c.name])
    flex, ours, dist = np.concatenate(flex), np.concatenate(ours), np.concatenate(dist)
    rows = []
    for lo, hi in zip(CLEARANCE_BINS[:-1], CLEARANCE_BINS[1:]):
        sel = (dist > lo) & (dist <= hi)
        n = int(sel.sum())
        rows.append({"from_m": lo, "to_m": None if np.isinf(hi) else hi, "grasps": n,
                     "flex_rate": float(flex[sel].mean()) if n else float("nan"),
                     "robust_rate": float(ours[sel].mean()) if n else float("nan")})
    return rows


def _c(d: dict) -> str:
    return f"{d['tp']}/{d['fp']}/{d['fn']}/{d['tn']}"


def _f(x: float) -> str:
    return "nan" if x != x else f"{x:.3f}"


def print_tables(fig: dict, console, per_object: bool) -> None:
    from rich.table import Table

    t = Table(title="against FleX (object_in_gripper); confusion = tp/fp/fn/tn, pooled over objects")
    for col in ("protocol/engine", "label", "confusion", "agreement", "kappa", "precision", "recall", "our rate", "FleX rate", "steps/grasp", "s"):
        t.add_column(col)
    for key, r in fig["runs"].items():
        steps = np.mean([v["steps_per_grasp"] for v in r["per_object"].values()])
        for lab in ("success", "robust"):
            d = r["pooled"][lab]
            t.add_row(key, lab, _c(d), _f(d["agreement"]), _f(d["kappa"]), _f(d["precision"]), _f(d["recall"]),
                      _f(d["pred_rate"]), _f(d["ref_rate"]), f"{steps:.0f}", f"{r['seconds']:.0f}")
    console.print(t)
    if per_object:
        for key, r in fig["runs"].items():
            t = Table(title=f"{key}: robust vs FleX per object")
            for col in ("object", "confusion", "agreement", "kappa", "precision", "recall", "our rate", "FleX rate"):
                t.add_column(col)
            for name, v in r["per_object"].items():
                d = v["robust"]
                t.add_row(name[:48], _c(d), _f(d["agreement"]), _f(d["kappa"]), _f(d["precision"]), _f(d["recall"]),
                          _f(d["pred_rate"]), _f(d["ref_rate"]))
            console.print(t)
    for key, rows in fig.get("by_clearance", {}).items():
        t = Table(title=f"{key}: positive rates by the nearer open finger's start distance (poses that do not cut in)")
        for col in ("start distance", "grasps", "FleX rate", "our robust rate"):
            t.add_column(col)
        for r in rows:
            span = f"{r['from_m'] * 1000:.0f}–{r['to_m'] * 1000:.0f} mm" if r["to_m"] is not None else f"over {r['from_m'] * 1000:.0f} mm"
            t.add_row(span, str(r["grasps"]), _f(r["flex_rate"]), _f(r["robust_rate"]))
        console.print(t)
    for title, sect in (("PyBullet vs MuJoCo (reference = MuJoCo)", "engines"), ("half timestep vs protocol (reference = protocol)", "half_dt")):
        if not fig[sect]:
            continue
        t = Table(title=title)
        for col in ("protocol", "label", "confusion", "agreement", "kappa"):
            t.add_column(col)
        for pid, labs in fig[sect].items():
            for lab, d in labs.items():
                t.add_row(pid, lab, _c(d), _f(d["agreement"]), _f(d["kappa"]))
        console.print(t)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from qdgset.sim.protocol import DEFAULT_PROTOCOL, get_protocol

    if args.sample < 0 or args.dr < 0 or args.threads < 1:
        raise ConfigError("--sample and --dr must be ≥ 0 and --threads ≥ 1")
    engines = [e.strip() for e in args.engines.split(",") if e.strip()]
    for e in engines:
        if e not in ("mujoco", "pybullet"):
            raise ConfigError(f"--engines: unknown engine {e!r}; known: mujoco, pybullet")
    names = args.protocols.split(",") if args.protocols else sorted({DEFAULT_PROTOCOL, "qdg-shake"})
    protocols = [get_protocol(n.strip()) for n in names if n.strip()]
    root = Path(args.acronym) if args.acronym else default_acronym_dir()
    if not root.is_dir():
        raise ConfigError(f"--acronym: no such folder {root}")
    if args.json:
        parent = Path(args.json).resolve().parent
        if not parent.is_dir() or not os.access(parent, os.W_OK):
            raise ConfigError(f"--json: cannot write into {parent}")
    console = Console(width=160)

    from qdgset.progress import Progress

    only = [s.strip() for s in args.objects.split(",")] if args.objects else None
    runs = len(protocols) * (len(engines) + (1 if args.half_dt else 0))
    with Progress("qdgset bench fidelity", unit="object runs") as prog:
        done = {"n": 0}

        def log(msg: str) -> None:
            prog.update(stage=msg)

        def step(msg: str) -> None:
            done["n"] += 1
            prog.update(completed=done["n"], stage=msg)

        cases = load_cases(root, sample=args.sample, seed=args.seed, only=only, log=log)
        if not cases:
            raise ConfigError(f"--objects {args.objects!r} matches no file under {root}/grasps")
        prog.update(total=runs * len(cases), stage=f"{len(cases)} objects, {sum(len(c.flex) for c in cases)} grasps")
        fig = run_bench(cases, protocols, engines, half=args.half_dt, dr=args.dr, seed=args.seed, threads=args.threads, progress=step)
    print_tables(fig, console, args.per_object)
    if args.json:
        Path(args.json).write_text(json.dumps(fig, indent=1))
    return 0
