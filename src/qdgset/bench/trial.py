"""``qdgset bench trial``: speed of the trial engine and agreement of its labels.

For each object (a box, pybullet_data's mug, and the YCB mug and tennis ball when
``../shared/objects/ycb`` is present), on poses sampled around the surface (pad centre up to 3.5 cm
inside a surface point, approach along a tilted inward normal — the kind of pose a search makes):

- collision queries per second (batched ``Evaluator.collides``);
- valid full trials per second on one thread (the nominal trial, no re-trials), with time by stage;
- the same trials at half the timestep (protocol ``qdg-shake-fine``): label agreement;
- the same trials on the PyBullet engine (when installed): trials per second, agreement, ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np


def register(sub) -> None:
    p = sub.add_parser("trial", help="trial engine speed, stage timings, and agreement with half-timestep and PyBullet runs")
    p.add_argument("--poses", type=int, default=2000, help="poses sampled per object (default 2000)")
    p.add_argument("--pybullet", type=int, default=150, help="valid poses re-run on PyBullet per object (0 = skip)")
    p.add_argument("--objects", default="box,pybullet_mug,ycb_mug,ycb_tennis_ball", help="comma-separated subset")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, help="also write the figures to this JSON file")
    p.set_defaults(func=run)


def _objects(names: list[str]):
    import trimesh

    from qdgset.objects.prepare import prepare_object

    shared = Path(os.environ.get("QDGSET_SHARED", Path(__file__).resolve().parents[3].parent / "shared"))
    ycb = shared / "objects" / "ycb"
    masses = {}
    if (ycb / "objects.json").exists():
        masses = {k: v["mass_kg"] for k, v in json.loads((ycb / "objects.json").read_text())["objects"].items()}
    for name in names:
        if name == "box":
            yield name, prepare_object(trimesh.creation.box(extents=[0.05, 0.07, 0.12]), mass=0.2, name="box")
        elif name == "pybullet_mug":
            import pybullet_data

            path = Path(pybullet_data.getDataPath()) / "objects" / "mug.obj"
            yield name, prepare_object(path, mass=0.1, name="pybullet_mug")
        elif name.startswith("ycb_"):
            key = {"ycb_mug": "025_mug", "ycb_tennis_ball": "056_tennis_ball", "ycb_cracker_box": "003_cracker_box",
                   "ycb_bowl": "024_bowl", "ycb_rubiks_cube": "077_rubiks_cube"}.get(name)
            if key is None or key not in masses:
                print(f"skipping {name}: YCB objects not found at {ycb}")
                continue
            yield name, prepare_object(ycb / f"{key}.stl", mass=masses[key], name=key)
        else:
            print(f"skipping unknown object {name!r}")


def _agree(a, b, idx_a=None) -> dict:
    out = {}
    for key in ("valid", "success", "robust"):
        x = getattr(a, key)
        y = getattr(b, key)
        out[key] = float(np.mean(x == y)) if len(x) else float("nan")
    out["fitness"] = float(np.mean(a.fitness == b.fitness)) if len(a) else float("nan")
    return out


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from qdgset.grippers.sampling import demo_poses
    from qdgset.sim.trial import Evaluator

    from qdgset.errors import ConfigError

    if args.poses < 1 or args.pybullet < 0:
        raise ConfigError("--poses must be at least 1 and --pybullet at least 0")
    console = Console(width=220)
    figures = {}
    for name, obj in _objects([s.strip() for s in args.objects.split(",") if s.strip()]):
        rng = np.random.default_rng(args.seed)
        poses = demo_poses(obj.mesh, args.poses, rng)
        ev = Evaluator(obj, "qdg-shake", threads=1)
        ev.collides(poses[:20])  # warm-up
        t0 = time.perf_counter()
        invalid = ev.collides(poses)
        t_coll = time.perf_counter() - t0
        valid_poses = poses[~invalid]
        t0 = time.perf_counter()
        res = ev.evaluate(valid_poses, seed=args.seed, dr_trials=0)
        t_eval = time.perf_counter() - t0
        sim_time = t_eval - res.timings.get("collision", 0.0)
        fine = Evaluator(obj, "qdg-shake-fine", threads=1)
        t0 = time.perf_counter()
        res_fine = fine.evaluate(valid_poses, seed=args.seed, dr_trials=0)
        t_fine = time.perf_counter() - t0
        f = {
            "parts": len(obj.parts),
            "poses": len(poses),
            "valid": int(res.valid.sum()),
            "success": int(res.success.sum()),
            "robust": int(res.robust.sum()),
            "collision_queries_per_s": len(poses) / t_coll,
            "valid_trials_per_s": len(valid_poses) / t_eval if t_eval > 0 else float("nan"),
            "mean_steps_per_trial": float(res.steps.mean()) if len(res) else 0.0,
            "stage_s": {k: round(v, 3) for k, v in res.timings.items()},
            "half_dt_trials_per_s": len(valid_poses) / t_fine if t_fine > 0 else float("nan"),
            "agreement_half_dt": _agree(res, res_fine),
        }
        if args.pybullet > 0:
            try:
                from qdgset.sim.pybullet_engine import PyBulletEvaluator
            except ImportError as exc:
                console.print(f"[yellow]PyBullet engine unavailable: {exc}[/]")
            else:
                sub = valid_poses[: args.pybullet]
                pb = PyBulletEvaluator(obj, "qdg-shake")
                t0 = time.perf_counter()
                res_pb = pb.evaluate(sub, seed=args.seed, dr_trials=0)
                t_pb = time.perf_counter() - t0
                t0 = time.perf_counter()
                res_mj = ev.evaluate(sub, seed=args.seed, dr_trials=0)
                t_mj = time.perf_counter() - t0
                f["pybullet"] = {
                    "trials": len(sub),
                    "pybullet_trials_per_s": len(sub) / t_pb,
                    "mujoco_trials_per_s_same_poses": len(sub) / t_mj,
                    "speed_ratio_mujoco_over_pybullet": t_pb / t_mj,
                    "agreement": _agree(res_mj, res_pb),
                }
        figures[name] = f

    table = Table(title="qdgset bench trial (one thread; this machine)")
    for col in ("object", "parts", "coll q/s", "valid trials/s", "steps/trial", "success/valid", "agree ½dt (succ/robust)", "PyBullet trials/s", "MuJoCo÷PyBullet", "agree PB (valid/succ/robust)"):
        table.add_column(col)
    for name, f in figures.items():
        pb = f.get("pybullet")
        a = f["agreement_half_dt"]
        table.add_row(
            name, str(f["parts"]), f"{f['collision_queries_per_s']:,.0f}", f"{f['valid_trials_per_s']:.1f}",
            f"{f['mean_steps_per_trial']:.0f}", f"{f['success']}/{f['valid']}", f"{a['success']:.3f}/{a['robust']:.3f}",
            f"{pb['pybullet_trials_per_s']:.1f}" if pb else "-",
            f"{pb['speed_ratio_mujoco_over_pybullet']:.1f}x" if pb else "-",
            "/".join(f"{pb['agreement'][k]:.2f}" for k in ("valid", "success", "robust")) if pb else "-",
        )
    console.print(table)
    for name, f in figures.items():
        console.print(f"{name}: time by stage (s) {f['stage_s']}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0
