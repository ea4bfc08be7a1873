"""``qdgset evaluate``: judge given grasp poses on one mesh and write a grasp file
(layout: :mod:`qdgset.dataset.graspfile`);
``qdgset demo``: evaluate a few hundred poses around a built-in object and print the outcomes.

Imports of the simulator, meshes and files are made inside the handlers: ``qdgset`` imports every
CLI module to build its parser, and MuJoCo, trimesh and h5py would add seconds to ``qdgset --help``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from qdgset.errors import ConfigError
from qdgset.grippers.load import BUILTIN, DEFAULT_GRIPPER
from qdgset.grippers.sampling import demo_poses
from qdgset.paths import check_output_file
from qdgset.sim.protocol import DEFAULT_PROTOCOL, with_label


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="judge given poses (an (N,4,4) .npy of T_object_gripper, or of a hand's grasp frame) on a mesh")
    p.add_argument("mesh", help="object mesh (any format trimesh reads), metres, object frame")
    p.add_argument("poses", help=".npy file holding an (N,4,4) array of T_object_gripper")
    _physics_options(p)
    p.add_argument("--engine", choices=["mujoco", "pybullet"], default="mujoco", help="physics engine (pybullet: second opinion)")
    p.add_argument("--synergy", default=None,
                   help="a hand's synergy for every pose: its name or index (required with a hand YAML as --gripper)")
    p.add_argument("--spread", type=float, default=None, help="a hand's spread joint value for every pose (rad; default its pre-shape)")
    p.add_argument("--out", required=True, help="grasp file to write (.h5)")
    p.set_defaults(func=run_evaluate)

    d = sub.add_parser("demo", help="evaluate a few hundred poses around a built-in object and print the outcome counts")
    d.add_argument("--n", type=int, default=300, help="number of poses (default 300)")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--dr", type=int, default=None, help="randomised re-trials per success (default: the protocol's)")
    d.set_defaults(func=run_demo)


def _physics_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mass", type=float, default=None, help="object mass in kg (default: density × volume)")
    p.add_argument("--density", type=float, default=None, help="density in kg/m³ when no mass is given")
    p.add_argument("--friction", type=float, default=1.0, help="friction coefficient of the object (default 1.0)")
    p.add_argument("--protocol", default=DEFAULT_PROTOCOL, help=f"trial protocol name (default {DEFAULT_PROTOCOL})")
    p.add_argument("--dr", type=int, default=None, help="randomised re-trials per success, all run (default: the protocol's; 0 = none)")
    add_label_options(p)
    p.add_argument("--seed", type=int, default=0, help="seed of the randomised re-trials")
    p.add_argument("--threads", type=int, default=1, help="simulation threads (default 1)")
    add_gripper_option(p)


def add_label_options(p: argparse.ArgumentParser) -> None:
    """``--p0`` and ``--confidence`` of a sequential robust label (docs/protocols.md, "The robust label")."""
    p.add_argument("--p0", type=float, default=None,
                   help="robust = hold probability ≥ P0 under the randomised re-trials (sequential label, qdg-shake@4+; default 0.8)")
    p.add_argument("--confidence", type=float, default=None,
                   help="posterior probability the robust label needs (sequential label; default 0.9)")


def add_gripper_option(p: argparse.ArgumentParser) -> None:
    """``--gripper``: a built-in name, a spec file or a hand YAML (docs/grippers.md)."""
    p.add_argument("--gripper", default=DEFAULT_GRIPPER,
                   help=f"gripper: {', '.join(BUILTIN)}, a spec file or a hand YAML (.yaml, docs/grippers.md); default {DEFAULT_GRIPPER}")


def print_unstable(n: int) -> None:
    """The one line a command prints when trials went unstable (MuJoCo's warnings are counted, not shown)."""
    if n:
        print(f"{n} trials went unstable in the simulator (counted as failed; in run/search_counters)")


def make_evaluator(obj, protocol: str, engine: str, threads: int, gripper=None):
    """The trial engine for ``engine`` ('mujoco' or 'pybullet') with ``gripper`` (default the Panda)."""
    if engine == "mujoco":
        from qdgset.sim.trial import Evaluator  # lazy: see the module docstring

        return Evaluator(obj, protocol, threads=threads, gripper=gripper)
    try:  # here: PyBullet is an optional extra
        from qdgset.sim.pybullet_engine import PyBulletEvaluator
    except ImportError as exc:  # pragma: no cover - depends on the optional extra
        raise ConfigError(f"the pybullet engine needs the 'pybullet' extra: pip install 'qdgset[pybullet]' ({exc})") from exc
    return PyBulletEvaluator(obj, protocol, gripper=gripper)


def load_poses(path: str) -> np.ndarray:
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{p}: no such file")
    try:
        poses = np.load(p, allow_pickle=False)
    except Exception as exc:
        raise ConfigError(f"{p}: not a readable .npy array ({exc})") from exc
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ConfigError(f"{p}: expected an (N,4,4) array of transforms, got shape {poses.shape}")
    return poses


def run_evaluate(args: argparse.Namespace) -> int:
    # lazy (see the module docstring): the grasp file, its run record, the object
    from qdgset.dataset.graspfile import GraspSet, ObjectInfo, file_sha256, write_grasp_file
    from qdgset.dataset.runrecord import evaluation_record, gripper_fields, hand_block
    from qdgset.grippers.hand import load_any_gripper
    from qdgset.objects.prepare import prepare_object

    poses = load_poses(args.poses)
    if not Path(args.mesh).exists():
        raise ConfigError(f"{args.mesh}: no such mesh file")
    out = check_output_file(args.out, suffixes=(".h5", ".hdf5"))
    if args.threads < 1:
        raise ConfigError("--threads must be at least 1")
    if args.dr is not None and args.dr < 0:
        raise ConfigError(f"--dr must be ≥ 0, got {args.dr}")
    gripper = load_any_gripper(args.gripper)
    hand = bool(getattr(gripper, "hand_genes", ()))
    if hand:
        if args.engine != "mujoco":
            raise ConfigError(f"--gripper {args.gripper} is a hand: the {args.engine} engine takes parallel-jaw grippers only")
        if args.synergy is None:
            raise ConfigError(f"--gripper {args.gripper} is a hand: give --synergy (one of {', '.join(s.name for s in gripper.synergies)})")
        synergy = gripper.synergies.index(gripper.synergy(int(args.synergy) if args.synergy.isdigit() else args.synergy))
    elif args.synergy is not None or args.spread is not None:
        raise ConfigError("--synergy and --spread are for a hand (--gripper HAND.yaml)")
    if hand and args.spread is not None and gripper.spread is None:
        raise ConfigError(f"hand {gripper.name} has no spread joint: --spread does not apply")
    obj = prepare_object(args.mesh, mass=args.mass, density=args.density, friction=args.friction)
    if hand:
        from qdgset.sim.engines import make_engine  # lazy: see the module docstring

        ev = make_engine(obj, gripper, args.protocol, threads=args.threads, p0=args.p0, confidence=args.confidence)
        ev.assign(poses, synergy, args.spread)
    else:
        ev = make_evaluator(obj, with_label(args.protocol, args.p0, args.confidence), args.engine, args.threads, gripper)
    t0 = time.perf_counter()
    res = ev.evaluate(poses, seed=args.seed, dr_trials=args.dr)
    elapsed = time.perf_counter() - t0
    record = evaluation_record(
        res, ev.protocol, ev.gripper, engine=args.engine, seed=args.seed,
        dr_trials=ev.protocol.dr_trials if args.dr is None else args.dr, robust_k=ev.robust_k, elapsed_s=elapsed,
        unstable_rollouts=ev.unstable_rollouts, decomposition=obj.decomposition,
    )
    info = ObjectInfo.from_prepared(obj, Path(args.mesh).name, sha256=file_sha256(args.mesh))
    grasps = GraspSet.from_result(poses, res.labels(), obj=info, run=record.attrs(), **gripper_fields(ev.gripper),
                                  hand=hand_block(ev, poses))
    write_grasp_file(out, grasps, mesh_path=args.mesh)
    print(_summary(res, elapsed))
    print_unstable(ev.unstable_rollouts)
    print(f"wrote {out}")
    return 0


def _summary(res, elapsed: float) -> str:
    n = len(res)
    q = res.quality[~np.isnan(res.quality)]
    parts = [
        f"{n} poses: {int(res.valid.sum())} valid, {int(res.touched.sum())} touched, {int(res.success.sum())} success,",
        f"fitness 0/1/2 = {np.bincount(res.fitness[res.success], minlength=3).tolist()} among successes,",
        f"{int(res.robust.sum())} robust; mean quality {q.mean():.2f} over {len(q)} measured" if len(q) else f"{int(res.robust.sum())} robust",
        f"({int(res.trials.sum())} simulated trials in {elapsed:.1f} s)",
    ]
    return " ".join(parts)


def run_demo(args: argparse.Namespace) -> int:
    import trimesh

    from qdgset.objects.prepare import prepare_object  # lazy: see the module docstring
    from qdgset.sim.trial import Evaluator

    if args.n < 1:
        raise ConfigError("--n must be at least 1")
    rng = np.random.default_rng(args.seed)
    mesh = trimesh.creation.box(extents=[0.05, 0.07, 0.12])
    obj = prepare_object(mesh, mass=0.2, name="box_5x7x12cm")
    ev = Evaluator(obj)
    poses = demo_poses(mesh, args.n, rng)
    t0 = time.perf_counter()
    res = ev.evaluate(poses, seed=args.seed, dr_trials=args.dr)
    elapsed = time.perf_counter() - t0
    print(f"object: built-in box 5 x 7 x 12 cm, 0.2 kg, protocol {ev.protocol.id}")
    print(_summary(res, elapsed))
    print(json.dumps({k: int(getattr(res, k).sum()) for k in ("valid", "touched", "success", "robust")}))
    return 0
