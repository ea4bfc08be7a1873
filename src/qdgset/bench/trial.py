"""``qdgset bench trial``: speed of the trial engine and agreement of its labels.

For each object (a box, pybullet_data's mug, and the YCB mug and tennis ball when
``../shared/objects/ycb`` is present), on poses sampled around the surface (pad centre up to 3.5 cm
inside a surface point, approach along a tilted inward normal — the kind of pose a search makes),
for the protocol asked (default: the default protocol) and a baseline protocol (default
``qdg-shake@1``), all on one thread:

- collision queries per second (batched ``Evaluator.collides``);
- valid full trials per second (the nominal trial, no re-trials), with time by stage;
- steps of a held trial (mean over held grasps) and simulated steps per held grasp (all steps
  spent on the batch divided by the grasps held), for both protocols and their ratio;
- the same trials at half the timestep, and on the PyBullet engine (when installed): agreement as
  confusion counts and Cohen's kappa (:mod:`qdgset.sim.metrics`), never plain accuracy, which
  mostly counts the easy negatives. These runs pay ``--dr`` randomised re-trials per success
  (default 3, the protocol's k), so that ``robust`` is the label a dataset carries (both shakes
  survived and the first min(k, ``--dr``) re-trials held); ``held`` is the nominal trial's own
  verdict (both shakes survived), the only one ``--dr 0`` has.

Imports of the simulator, meshes and files are made inside the functions that need them: ``qdgset``
imports every ``qdgset.bench`` module when it builds its parser (each registers its ``bench``
section), and MuJoCo, trimesh and h5py would add seconds to ``qdgset --help``.
PyBullet is an optional extra.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from qdgset.bench.objects import PYBULLET_MUG_MASS, YCB_KEYS, pybullet_mug_path, ycb_objects
from qdgset.errors import ConfigError
from qdgset.grippers.sampling import demo_poses
from qdgset.progress import Progress
from qdgset.sim.metrics import confusion
from qdgset.sim.protocol import DEFAULT_PROTOCOL


def register(sub) -> None:
    p = sub.add_parser("trial", help="trial engine speed, stage timings, and agreement with half-timestep and PyBullet runs")
    p.add_argument("--poses", type=int, default=2000, help="poses sampled per object (default 2000)")
    p.add_argument("--pybullet", type=int, default=150, help="valid poses re-run on PyBullet per object (0 = skip)")
    p.add_argument("--objects", default="box,pybullet_mug,ycb_mug,ycb_tennis_ball", help="comma-separated subset")
    p.add_argument("--protocol", default=DEFAULT_PROTOCOL, help=f"trial protocol (default {DEFAULT_PROTOCOL})")
    p.add_argument("--baseline", default="qdg-shake@1", help="protocol to compare speed and labels with ('' = none; default qdg-shake@1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--dr", type=int, default=None,
                   help="randomised re-trials per success in the half-timestep and PyBullet runs (default: what the "
                        "protocol's robust label needs, 3 for k of k; 0 = the nominal trial alone)")
    p.add_argument("--gripper", default="panda", help="gripper: panda, wsg50 or a spec file (default panda)")
    p.add_argument("--json", default=None, help="also write the figures to this JSON file")
    p.set_defaults(func=run)


def _objects(names: list[str]):
    import trimesh

    from qdgset.objects.prepare import prepare_object  # lazy: see the module docstring

    ycb = {name: (path, mass) for name, path, mass in ycb_objects(names)}
    for name in names:
        if name == "box":
            yield name, prepare_object(trimesh.creation.box(extents=[0.05, 0.07, 0.12]), mass=0.2, name="box")
        elif name == "pybullet_mug" and pybullet_mug_path():
            yield name, prepare_object(pybullet_mug_path(), mass=PYBULLET_MUG_MASS, name="pybullet_mug")
        elif name in ycb:
            path, mass = ycb[name]
            yield name, prepare_object(path, mass=mass, name=YCB_KEYS[name])
        elif name not in YCB_KEYS:
            print(f"skipping unknown object {name!r}")


def _agree(a, b) -> dict:
    """Confusion and kappa of ``a``'s labels against the reference ``b``: valid, success, held (the
    nominal trial survived both shakes) and robust (held, and the first k re-trials too)."""
    out = {key: confusion(getattr(a, key), getattr(b, key)) for key in ("valid", "success", "robust")}
    out["held"] = confusion(np.asarray(a.fitness) == 2, np.asarray(b.fitness) == 2)
    return out


def _held_costs(res) -> dict:
    held = res.robust.astype(bool)
    n = int(held.sum())
    return {
        "held": n,
        "steps_per_held_trial": float(res.steps[held].mean()) if n else float("nan"),
        "steps_per_held_grasp": float(res.steps.sum() / n) if n else float("nan"),
    }


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from qdgset.grippers.hand import load_any_gripper  # lazy: see the module docstring
    from qdgset.sim.engines import engine_protocol, is_hand

    if args.poses < 1 or args.pybullet < 0 or (args.dr is not None and args.dr < 0):
        raise ConfigError("--poses must be at least 1, and --pybullet and --dr at least 0")
    gripper = load_any_gripper(getattr(args, "gripper", None))
    protocol = engine_protocol(args.protocol, gripper)
    if args.dr is None:
        args.dr = protocol.label_rule().trials_cap
    baseline = None
    if is_hand(gripper):  # one hand trial so far, and no PyBullet hand: the half-timestep check only
        if args.baseline or args.pybullet:
            print(f"{gripper.name} is a hand: no baseline protocol or PyBullet run (qdg-hand@1 and @2 share one trial; "
                  "the PyBullet engine takes parallel-jaw grippers only)")
        args.pybullet = 0
    elif args.baseline:
        baseline = engine_protocol(args.baseline, gripper)
    args.gripper_spec = gripper
    fine = protocol.with_(name=f"{protocol.name}-halfdt", timestep=protocol.timestep / 2)
    console = Console(width=220)
    figures = {}
    names = [s.strip() for s in args.objects.split(",") if s.strip()]
    prog = Progress("qdgset bench trial", total=len(names), unit="objects")

    def log(msg: str, done: int | None = None) -> None:
        prog.update(stage=msg, completed=done)

    with prog:
        _run_objects(args, names, protocol, baseline, fine, figures, log, console)
        prog.update(completed=len(names))
    _print(args, figures, protocol, baseline, console)
    return 0


def _run_objects(args, names, protocol, baseline, fine, figures, log, console) -> None:
    from qdgset.search.baselines import draw_hand_configs  # lazy: see the module docstring
    from qdgset.sim.engines import is_hand, make_engine

    gripper = args.gripper_spec

    def engine(obj, proto):
        e = make_engine(obj, gripper, proto, threads=1)
        if configs is not None:  # a hand: every engine gets the same configuration of each pose
            e.assign(poses, *configs)
        return e

    for k, (name, obj) in enumerate(_objects(names)):
        log(f"{name}: {args.poses} poses")
        rng = np.random.default_rng(args.seed)
        poses = demo_poses(obj.mesh, args.poses, rng, gripper=gripper)
        configs = draw_hand_configs(gripper, len(poses), rng) if is_hand(gripper) else None
        ev = engine(obj, protocol)
        ev.collides(poses[:20])  # warm-up
        t0 = time.perf_counter()
        invalid = ev.collides(poses)
        t_coll = time.perf_counter() - t0
        valid_poses = poses[~invalid]
        t0 = time.perf_counter()
        res = ev.evaluate(valid_poses, seed=args.seed, dr_trials=0)
        t_eval = time.perf_counter() - t0
        f = {
            "protocol": protocol.id,
            "gripper": gripper.name,
            "parts": len(obj.parts),
            "poses": len(poses),
            "valid": int(res.valid.sum()),
            "success": int(res.success.sum()),
            "robust": int(res.robust.sum()),
            "collision_queries_per_s": len(poses) / t_coll,
            "valid_trials_per_s": len(valid_poses) / t_eval if t_eval > 0 else float("nan"),
            "mean_steps_per_trial": float(res.steps.mean()) if len(res) else 0.0,
            "stage_s": {k: round(v, 3) for k, v in res.timings.items()},
            **_held_costs(res),
        }
        dr = int(getattr(args, "dr", 0))
        f["dr"] = dr
        res_dr = ev.evaluate(valid_poses, seed=args.seed, dr_trials=dr) if dr else res
        if baseline is not None:
            log(f"{name}: baseline {baseline.id}")
            bev = engine(obj, baseline)
            t0 = time.perf_counter()
            bres = bev.evaluate(valid_poses, seed=args.seed, dr_trials=0)
            t_base = time.perf_counter() - t0
            f["baseline"] = {
                "protocol": baseline.id,
                "valid_trials_per_s": len(valid_poses) / t_base if t_base > 0 else float("nan"),
                **_held_costs(bres),
                "agreement": _agree(res, bres),
                # the dataset's label (robust with the first min(3, dr) re-trials), untimed
                "agreement_dr": _agree(res_dr, bev.evaluate(valid_poses, seed=args.seed, dr_trials=dr)) if dr else None,
            }
        log(f"{name}: half timestep")
        res_fine = engine(obj, fine).evaluate(valid_poses, seed=args.seed, dr_trials=dr)
        f["agreement_half_dt"] = _agree(res_dr, res_fine)
        if args.pybullet > 0:
            pb = _pybullet_figures(obj, ev, protocol, gripper, valid_poses[: args.pybullet], args.seed, dr, console, log, name)
            if pb is not None:
                f["pybullet"] = pb
        figures[name] = f
        log(f"{name}: done", done=len(figures))


def _pybullet_figures(obj, ev, protocol, gripper, sub, seed: int, dr: int, console, log, name: str) -> dict | None:
    """The same poses on PyBullet and on MuJoCo: speeds and agreement (None where PyBullet is absent)."""
    try:  # here: PyBullet is an optional extra
        from qdgset.sim.pybullet_engine import PyBulletEvaluator
    except ImportError as exc:
        console.print(f"[yellow]PyBullet engine unavailable: {exc}[/]")
        return None
    log(f"{name}: PyBullet on {len(sub)} poses")
    with PyBulletEvaluator(obj, protocol, gripper=gripper) as pb:
        t0 = time.perf_counter()
        res_pb = pb.evaluate(sub, seed=seed, dr_trials=dr)
        t_pb = time.perf_counter() - t0
    t0 = time.perf_counter()
    res_mj = ev.evaluate(sub, seed=seed, dr_trials=dr)
    t_mj = time.perf_counter() - t0
    return {
        "trials": len(sub),
        "pybullet_trials_per_s": len(sub) / t_pb,
        "mujoco_trials_per_s_same_poses": len(sub) / t_mj,
        "speed_ratio_mujoco_over_pybullet": t_pb / t_mj,
        "agreement": _agree(res_pb, res_mj),
    }


def _print(args, figures, protocol, baseline, console) -> None:
    from rich.table import Table

    def k(d: dict) -> str:
        x = d["kappa"]
        return "nan" if x != x else f"{x:.2f}"

    def cm(d: dict) -> str:
        return f"{d['tp']}/{d['fp']}/{d['fn']}/{d['tn']}"

    dr = int(getattr(args, "dr", 0))
    table = Table(title=f"qdgset bench trial: {protocol.id} (one thread; this machine); kappa and confusion tp/fp/fn/tn "
                        f"against the reference; agreement runs with {dr} re-trials per success")
    for col in ("object", "parts", "coll q/s", "valid trials/s", "steps/held trial", "steps/held grasp",
                "½dt: held κ / robust κ (conf.)", "PyBullet: success κ / held κ / robust κ (conf.)", "MuJoCo÷PyBullet"):
        table.add_column(col)
    for name, f in figures.items():
        pb = f.get("pybullet")
        a = f["agreement_half_dt"]
        table.add_row(
            name, str(f["parts"]), f"{f['collision_queries_per_s']:,.0f}", f"{f['valid_trials_per_s']:.1f}",
            f"{f['steps_per_held_trial']:.0f}", f"{f['steps_per_held_grasp']:.0f}",
            f"{k(a['held'])} / {k(a['robust'])} ({cm(a['robust'])})",
            f"{k(pb['agreement']['success'])} / {k(pb['agreement']['held'])} / {k(pb['agreement']['robust'])} "
            f"({cm(pb['agreement']['robust'])})" if pb else "-",
            f"{pb['speed_ratio_mujoco_over_pybullet']:.1f}x" if pb else "-",
        )
    console.print(table)
    console.print("held = the nominal trial survived both shakes; robust = held, and its first min(3, --dr) re-trials too "
                  "(the label a dataset carries; = held with --dr 0)")
    if baseline is not None:
        t2 = Table(title=f"{protocol.id} against {baseline.id} on the same poses")
        for col in ("object", f"{baseline.id} trials/s", f"{protocol.id} trials/s", f"steps/held trial {baseline.id}",
                    f"steps/held trial {protocol.id}", "ratio", "steps/held grasp ratio", "held κ between them",
                    f"robust κ between them ({dr} re-trials; conf.)"):
            t2.add_column(col)
        for name, f in figures.items():
            b = f["baseline"]
            t2.add_row(
                name, f"{b['valid_trials_per_s']:.1f}", f"{f['valid_trials_per_s']:.1f}", f"{b['steps_per_held_trial']:.0f}",
                f"{f['steps_per_held_trial']:.0f}", f"{b['steps_per_held_trial'] / f['steps_per_held_trial']:.2f}x",
                f"{b['steps_per_held_grasp'] / f['steps_per_held_grasp']:.2f}x", k(b["agreement"]["held"]),
                f"{k(b['agreement_dr']['robust'])} ({cm(b['agreement_dr']['robust'])})" if b.get("agreement_dr") else "-",
            )
        console.print(t2)
    for name, f in figures.items():
        console.print(f"{name}: time by stage (s) {f['stage_s']}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
