"""``qdgset bench fidelity``: how our labels compare with ACRONYM's FleX labels, across engines and timesteps.

For every ACRONYM grasp file in a folder (``grasps/*.h5`` plus the meshes they name, ACRONYM's own
layout; default ``../shared/acronym`` beside the checkout, or ``--acronym DIR``), each asked protocol
judges the file's grasps (all, or ``--sample N`` per object drawn with ``--seed``) and we report, per
object and pooled over objects (counts added):

- ``success`` and ``robust`` against ACRONYM's ``object_in_gripper``: confusion counts (tp, fp, fn,
  tn), agreement, Cohen's kappa, precision, recall (:mod:`qdgset.sim.metrics`);
- MuJoCo against PyBullet on the same poses (``--engines mujoco,pybullet``);
- each protocol against itself at half the timestep (``--half-dt``);
- each protocol after the first against the first, on MuJoCo (whether a new version moves labels);
- FleX's positive rate and ours by the nearer open finger's start distance and by the object's
  width across the pads, and how well FleX's labels agree with those of neighbouring grasps of
  the same file (:func:`flex_self_agreement`).

The FleX trial is a single nominal trial, so the comparison uses our nominal trial too (``--dr 0``:
``robust`` = the trial's hold criterion on the unperturbed pose); ``--dr K`` adds re-trials.
Masses and friction are the files' own (ACRONYM: density 150 kg/m³, friction 1.0).

Imports of the simulator, meshes and files are made inside the functions that need them: ``qdgset``
imports every ``qdgset.bench`` module when it builds its parser (each registers its ``bench``
section), and MuJoCo, trimesh and h5py would add seconds to ``qdgset --help``.
PyBullet is an optional extra.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qdgset.bench.objects import acronym_dir, acronym_mesh
from qdgset.errors import ConfigError
from qdgset.progress import Progress
from qdgset.sim.metrics import confusion, pool
from qdgset.sim.protocol import DEFAULT_PROTOCOL, get_protocol


def register(sub) -> None:
    p = sub.add_parser("fidelity", help="labels against ACRONYM's FleX labels, MuJoCo vs PyBullet, and against half the timestep")
    p.add_argument("--acronym", default=None, help="ACRONYM folder (grasps/*.h5 + meshes/); default ../shared/acronym")
    p.add_argument("--protocols", default=None, help="comma-separated protocols (default: the default protocol and qdg-shake@1); "
                   "each after the first is also compared with the first")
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
    all_transforms: np.ndarray  # every grasp of the file
    all_flex: np.ndarray


def load_cases(root: str | os.PathLike, *, sample: int = 0, seed: int = 0, only: list[str] | None = None,
               log=print) -> list[AcronymCase]:
    """Read every grasp file under ``root/grasps`` and prepare its object (CoACD results are cached)."""
    # lazy: see the module docstring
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
        flex = a.object_in_gripper > 0.5
        cases.append(AcronymCase(f.stem, f.stem.split("_")[0], obj, a.transforms[idx], flex[idx], idx, a.transforms, flex))
    return cases


def half_dt(protocol):
    """The same protocol at half its timestep (the reference for timestep dependence)."""
    p = get_protocol(protocol)
    return p.with_(name=f"{p.name}-halfdt", timestep=p.timestep / 2)


def _labels(res) -> dict:
    return {"valid": res.valid.astype(bool), "success": res.success.astype(bool), "robust": res.robust.astype(bool)}


def evaluate_case(case: AcronymCase, protocol, engine: str, *, dr: int, seed: int, threads: int):
    """TrialResults of ``case``'s grasps under ``protocol`` on ``engine``, the seconds it took, and
    the MuJoCo Evaluator that ran them (None for PyBullet, whose evaluator is closed)."""
    t0 = time.perf_counter()
    if engine == "mujoco":
        from qdgset.sim.trial import Evaluator  # lazy: see the module docstring

        ev = Evaluator(case.obj, protocol, threads=threads)
        res = ev.evaluate(case.transforms, seed=seed, dr_trials=dr)
    elif engine == "pybullet":
        from qdgset.sim.pybullet_engine import PyBulletEvaluator  # here: PyBullet is an optional extra

        with PyBulletEvaluator(case.obj, protocol) as pb:
            res = pb.evaluate(case.transforms, seed=seed, dr_trials=dr)
        ev = None
    else:
        raise ConfigError(f"unknown engine {engine!r}; known: mujoco, pybullet")
    return res, time.perf_counter() - t0, ev


def run_bench(cases: list[AcronymCase], protocols: list, engines: list[str], *, half: bool, dr: int, seed: int,
              threads: int, progress=None) -> dict:
    """Every figure of the bench (see the module docstring), as a JSON-ready dict."""
    out: dict = {"objects": [c.name for c in cases], "runs": {}, "engines": {}, "half_dt": {}, "between": {},
                 "by_clearance": {}, "by_width": {}, "flex_self": flex_self_agreement(cases)}
    results: dict = {}
    gaps: dict = {}  # per object: the nearer open finger's distance and the width across the pads (m)
    for p in protocols:
        p = get_protocol(p)
        runs = [(p, e) for e in engines] + ([(half_dt(p), "mujoco")] if half else [])
        for pp, eng in runs:
            key = f"{pp.id}/{eng}"
            per = {}
            for c in cases:
                res, dt, ev = evaluate_case(c, pp, eng, dr=dr, seed=seed, threads=threads)
                if eng == "mujoco" and pp.id == p.id and c.name not in gaps:
                    gaps[c.name] = (ev.finger_clearance(c.transforms).min(axis=1), width_across_pads(c.obj.mesh, c.transforms))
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
                robust = {c.name: results[(key, c.name)]["robust"] for c in cases}
                out["by_clearance"][key], out["by_width"][key] = _by_start_gaps(cases, robust, gaps)
            out["runs"][key] = {
                "per_object": per,
                "pooled": {k: pool([v[k] for v in per.values()]) for k in ("success", "robust")},
                "seconds": sum(v["seconds"] for v in per.values()),
            }
        if "pybullet" in engines and "mujoco" in engines:
            out["engines"][p.id] = _against(results, cases, f"{p.id}/pybullet", f"{p.id}/mujoco")
        if half:
            out["half_dt"][p.id] = _against(results, cases, f"{half_dt(p).id}/mujoco", f"{p.id}/mujoco")
    # Each later protocol's MuJoCo labels against the first one's: do the labels stay in place?
    ids = [get_protocol(p).id for p in protocols]
    if "mujoco" in engines:
        for pid in ids[1:]:
            out["between"][f"{pid} vs {ids[0]}"] = _against(results, cases, f"{pid}/mujoco", f"{ids[0]}/mujoco")
    return out


def _against(results: dict, cases, run: str, ref: str) -> dict:
    """Pooled agreement of run ``run``'s labels with run ``ref``'s over the same grasps (keys of
    ``results``: (run, object name))."""
    return {k: pool([confusion(results[(run, c.name)][k], results[(ref, c.name)][k]) for c in cases])
            for k in ("valid", "success", "robust")}


#: Bins (m) of the nearer open finger's start distance for ``by_clearance``.
CLEARANCE_BINS = (0.0, 0.002, 0.005, 0.01, 0.02, np.inf)
#: Bins (m) of the object's width across the pads for ``by_width``.
WIDTH_BINS = (0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07, np.inf)


def _by_start_gaps(cases, robust: dict, gaps: dict) -> tuple[list[dict], list[dict]]:
    """FleX's positive rate and ours (robust), over the poses that do not cut into the object, by
    how near the nearer open finger starts to it and by the object's width across the pads
    (docs/protocols.md, where FleX disagrees). ``gaps``: per object, (nearer finger's distance,
    width), measured with the evaluator of the protocol's own MuJoCo run."""
    flex, ours, near, width = [], [], [], []
    for c in cases:
        flex.append(c.flex)
        ours.append(robust[c.name])
        near.append(gaps[c.name][0])
        width.append(gaps[c.name][1])
    flex, ours, near, width = (np.concatenate(a) for a in (flex, ours, near, width))
    width = np.where(near > 0, width, np.nan)
    return _rates(flex, ours, near, CLEARANCE_BINS), _rates(flex, ours, width, WIDTH_BINS)


def width_across_pads(mesh, poses: np.ndarray) -> np.ndarray:
    """(n,) the object's width (m) along the closing axis through the pad centre of the open Panda
    at each ``T_object_gripper``: the open pads' gap less the distance from each pad's inner face
    to the surface it faces; NaN where a ray from either pad meets nothing within the gap."""
    from qdgset.grippers.load import load_gripper  # lazy: see the module docstring

    hand = load_gripper(None)  # ACRONYM's grasps are the Panda's
    left, right = hand.fingers_at(hand.max_finger)
    gap = float(left[:, 0].min() - right[:, 0].max())  # between the open pads' inner faces
    tcp = poses[:, :3, 3] + poses[:, :3, 2] * hand.tcp_z
    x = poses[:, :3, 0]
    n = len(poses)
    hit = np.full((n, 2), np.nan)
    for k, sign in enumerate((1.0, -1.0)):  # left pad (+x) looks along -x, right pad along +x
        origins = tcp + sign * 0.5 * gap * x
        locs, ray, _ = mesh.ray.intersects_location(origins, -sign * x, multiple_hits=True)
        if len(ray):
            d = np.linalg.norm(locs - origins[ray], axis=1)
            best = np.full(n, np.inf)
            np.minimum.at(best, ray, d)
            hit[:, k] = np.where(best <= gap, best, np.nan)
    return gap - hit.sum(axis=1)


def _rates(flex: np.ndarray, ours: np.ndarray, value: np.ndarray, bins) -> list[dict]:
    rows = []
    for lo, hi in zip(bins[:-1], bins[1:]):
        sel = (value > lo) & (value <= hi)
        n = int(sel.sum())
        rows.append({"from_m": lo, "to_m": None if np.isinf(hi) else hi, "grasps": n,
                     "flex_rate": float(flex[sel].mean()) if n else float("nan"),
                     "robust_rate": float(ours[sel].mean()) if n else float("nan")})
    return rows


#: (mm, degrees): how near two grasps must be for :func:`flex_self_agreement`.
NEIGHBOURS = ((2.0, 2.0), (3.0, 3.0), (5.0, 5.0), (10.0, 10.0))


def flex_self_agreement(cases) -> list[dict]:
    """How well FleX's labels agree with themselves: over every pair of grasps of one file whose pad
    centres lie within d mm and whose orientations within d degrees (the hand's half-turn about its
    approach axis counts as the same grasp), pooled, the pairs' agreement and Cohen's kappa of one
    label against the other (both orders), over all of each file's grasps, not only the sample's.
    It says how much FleX's label changes between near-identical grasps, i.e. whether a
    disagreement with it is systematic or FleX's own scatter (docs/protocols.md)."""
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    from qdgset.grippers.load import load_gripper  # lazy: see the module docstring

    tcp_z = load_gripper(None).tcp_z
    flip = np.diag([-1.0, -1.0, 1.0])
    rows = []
    for mm, deg in NEIGHBOURS:
        a, b = [], []
        for c in cases:
            T, lab = c.all_transforms, c.all_flex
            tcp = T[:, :3, 3] + T[:, :3, 2] * tcp_z
            pairs = cKDTree(tcp).query_pairs(mm / 1000.0, output_type="ndarray")
            if not len(pairs):
                continue
            rel = np.einsum("nji,njk->nik", T[pairs[:, 0], :3, :3], T[pairs[:, 1], :3, :3])
            ang = np.minimum(Rotation.from_matrix(rel).magnitude(), Rotation.from_matrix(rel @ flip).magnitude())
            p = pairs[np.degrees(ang) <= deg]
            a += [lab[p[:, 0]], lab[p[:, 1]]]
            b += [lab[p[:, 1]], lab[p[:, 0]]]
        if a:
            d = confusion(np.concatenate(a), np.concatenate(b))
            rows.append({"mm": mm, "deg": deg, "pairs": d["n"] // 2, "agreement": d["agreement"], "kappa": d["kappa"]})
        else:
            rows.append({"mm": mm, "deg": deg, "pairs": 0, "agreement": float("nan"), "kappa": float("nan")})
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
    for sect, what, head in (("by_clearance", "the nearer open finger's start distance", "start distance"),
                             ("by_width", "the object's width across the pads (along the closing axis through the pad centre)", "width")):
        for key, rows in fig.get(sect, {}).items():
            t = Table(title=f"{key}: positive rates by {what} (poses that do not cut in)")
            for col in (head, "grasps", "FleX rate", "our robust rate"):
                t.add_column(col)
            for r in rows:
                span = f"{r['from_m'] * 1000:.0f}–{r['to_m'] * 1000:.0f} mm" if r["to_m"] is not None else f"over {r['from_m'] * 1000:.0f} mm"
                t.add_row(span, str(r["grasps"]), _f(r["flex_rate"]), _f(r["robust_rate"]))
            console.print(t)
    if fig.get("flex_self"):
        t = Table(title="FleX against itself: pairs of a file's grasps within d mm (pad centre) and d degrees, all grasps of each file")
        for col in ("within", "pairs", "agreement", "kappa"):
            t.add_column(col)
        for r in fig["flex_self"]:
            t.add_row(f"{r['mm']:.0f} mm, {r['deg']:.0f}°", str(r["pairs"]), _f(r["agreement"]), _f(r["kappa"]))
        console.print(t)
    for title, sect in (("PyBullet vs MuJoCo (reference = MuJoCo)", "engines"), ("half timestep vs protocol (reference = protocol)", "half_dt"),
                        ("protocols against the first one asked (reference = the first; MuJoCo)", "between")):
        if not fig.get(sect):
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

    if args.sample < 0 or args.dr < 0 or args.threads < 1:
        raise ConfigError("--sample and --dr must be ≥ 0 and --threads ≥ 1")
    engines = [e.strip() for e in args.engines.split(",") if e.strip()]
    for e in engines:
        if e not in ("mujoco", "pybullet"):
            raise ConfigError(f"--engines: unknown engine {e!r}; known: mujoco, pybullet")
    names = args.protocols.split(",") if args.protocols else [DEFAULT_PROTOCOL, "qdg-shake@1"]
    protocols = list({p.id: p for p in (get_protocol(n.strip()) for n in names if n.strip())}.values())  # once each
    root = Path(args.acronym) if args.acronym else default_acronym_dir()
    if not root.is_dir():
        raise ConfigError(f"--acronym: no such folder {root}")
    if args.json:
        parent = Path(args.json).resolve().parent
        if not parent.is_dir() or not os.access(parent, os.W_OK):
            raise ConfigError(f"--json: cannot write into {parent}")
    console = Console(width=160)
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
