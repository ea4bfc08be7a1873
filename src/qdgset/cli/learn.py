"""``qdgset train DATASET|GRASPS.h5 ... --out MODEL`` and ``qdgset score MODEL MESH|VIEWS.h5 POSES.npy
--out SCORES.npy``: a grasp-success model learned from qdgset data, and its probabilities for any
poses on any mesh or camera view (docs/learning.md). ``qdgset train --convert OLD --out NEW
--trust-pickle`` rewrites a model file of the old pickled format in the current one (the only
command that unpickles anything, and only with that flag).

Imports of the learner, meshes and files are made inside the handlers: ``qdgset`` imports every
CLI module to build its parser, and scikit-learn would add to ``qdgset --help``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from qdgset.errors import ConfigError
from qdgset.paths import check_output_file


def register(sub: argparse._SubParsersAction) -> None:
    t = sub.add_parser("train", help="learn a grasp-success model from datasets or grasp files",
                       description="Learn P(robust) of a grasp from the object's surface around the hand; objects are "
                       "split into training and validation objects (never grasps), early stopping on the latter. "
                       "With --convert OLD.qdgm --trust-pickle it trains nothing and rewrites a model file of the old "
                       "pickled format in the current one.")
    t.add_argument("inputs", nargs="*", metavar="DATASET|GRASPS.h5", help="qdgset dataset folders or grasp files")
    t.add_argument("--label", choices=["robust", "flex"], default="robust",
                   help="robust: qdgset's label (default); flex: ACRONYM's FleX label of imported ACRONYM files")
    t.add_argument("--seed", type=int, default=0, help="seed of the split, the subsample and the trees (default 0)")
    t.add_argument("--val-share", type=float, default=0.2, help="share of each source's objects used for validation (default 0.2)")
    t.add_argument("--max-per-object", type=int, default=5000, help="grasps per object at most, a seeded subsample (default 5000)")
    t.add_argument("--max-trees", type=int, default=400, help="boosting rounds at most (default 400; early stopping on validation objects)")
    t.add_argument("--input", choices=["mesh", "view"], default="mesh",
                   help="what the model sees: mesh (the whole surface, default) or view (one camera view's partial "
                        "point cloud per grasp, of --views rendered per object)")
    t.add_argument("--views", type=int, default=8, help="views rendered per object for --input view (default 8)")
    t.add_argument("--quiet", action="store_true", help="no progress lines")
    t.add_argument("--convert", default=None, metavar="OLD.qdgm",
                   help="train nothing: rewrite a model file of the old format 1 (its estimator a pickle) in the "
                        "current format (trees as arrays, loading runs no code); needs --trust-pickle")
    t.add_argument("--trust-pickle", action="store_true",
                   help="with --convert only: allow unpickling OLD.qdgm, which runs any code it holds; give it only "
                        "for a file whose origin you trust")
    t.add_argument("--out", required=True, metavar="MODEL", help="model file to write (.qdgm)")
    t.set_defaults(func=run_train)

    s = sub.add_parser("score", help="P(robust) of poses on a mesh from a trained model",
                       description="Score (N,4,4) T_object_gripper poses on a mesh with a model from `qdgset train`.")
    s.add_argument("model", metavar="MODEL", help="model file (qdgset train)")
    s.add_argument("mesh", metavar="MESH|VIEWS.h5", help="object mesh, metres, the poses' frame; or a views file "
                   "(qdgset render) whose view --view is the input")
    s.add_argument("--view", type=int, default=0, help="the view of a views file to score on (default 0)")
    s.add_argument("poses", metavar="POSES.npy", help="(N,4,4) array of T_object_gripper")
    s.add_argument("--gripper", default=None, help="the gripper the poses are for (default: the model's; another is refused)")
    s.add_argument("--out", required=True, metavar="SCORES.npy", help="(N,) float32 probabilities to write")
    s.set_defaults(func=run_score)


def run_train(args: argparse.Namespace) -> int:
    if args.convert is not None:
        if args.inputs:
            raise ConfigError("--convert takes no DATASET|GRASPS.h5 (it trains nothing)")
        return run_convert(args)
    if args.trust_pickle:
        raise ConfigError("--trust-pickle goes with --convert only")
    if not args.inputs:
        raise ConfigError("give DATASET|GRASPS.h5 to train on (or --convert OLD.qdgm)")
    # lazy: see the module docstring
    from qdgset.learn.features import FeatureSpec
    from qdgset.pipeline.training import train_model

    out = check_output_file(args.out, suffixes=(".qdgm",))
    log = None if args.quiet else (lambda m: print(f"qdgset train: {m}", file=sys.stderr))
    t0 = time.perf_counter()
    model = train_model(args.inputs, label=args.label, seed=args.seed, val_share=args.val_share,
                        max_per_object=args.max_per_object, max_trees=args.max_trees, log=log,
                        features=FeatureSpec(input=args.input, views=args.views))
    model.save(out)
    fitm = model.meta["fit"]
    auc = "n/a (no validation object with both labels)" if fitm["val_auc"] is None else f"{fitm['val_auc']:.3f}"
    print(f"trained on {len(model.meta['train_objects'])} objects ({model.meta['train_grasps']:,} grasps), "
          f"{fitm['rounds']} trees; validation ROC AUC {auc} on {len(model.meta['val_objects'])} objects; "
          f"{time.perf_counter() - t0:.1f} s; wrote {out}")
    return 0


def run_convert(args: argparse.Namespace) -> int:
    """``train --convert OLD --out NEW [--trust-pickle]``: OLD is read (and refused without the flag)
    before NEW's folder is checked or anything is written."""
    from qdgset.learn.model import convert_pickled_model  # lazy: see the module docstring

    if Path(args.out).suffix.lower() != ".qdgm":
        raise ConfigError(f"--out {args.out}: expected a .qdgm file name")
    if Path(args.out).resolve() == Path(args.convert).resolve():
        raise ConfigError(f"--out {args.out}: give a new file, not the one converted")
    model = convert_pickled_model(args.convert, trust_pickle=args.trust_pickle)
    out = check_output_file(args.out, suffixes=(".qdgm",))
    model.save(out)
    print(f"converted {args.convert} ({model.estimator.n_trees} trees) to the current model format; wrote {out}")
    return 0


def run_score(args: argparse.Namespace) -> int:
    # lazy: see the module docstring
    from qdgset.cli.evaluate import load_poses
    from qdgset.grippers.hand import is_hand_file
    from qdgset.grippers.load import load_gripper
    from qdgset.learn.model import load_model
    from qdgset.objects.load import load_object_mesh

    if args.gripper is not None and is_hand_file(args.gripper):
        raise ConfigError(f"--gripper {args.gripper} is a hand: grasp models score parallel-jaw grasps only (so far)")
    model = load_model(args.model)
    gripper = load_gripper(args.gripper if args.gripper is not None else model.meta.get("gripper"))
    model.check(gripper)
    poses = load_poses(args.poses)
    if not Path(args.mesh).exists():
        raise ConfigError(f"{args.mesh}: no such mesh file")
    out = check_output_file(args.out, suffixes=(".npy",))
    if Path(args.mesh).suffix.lower() in (".h5", ".hdf5"):
        from qdgset.dataset.views import read_views  # lazy: see the module docstring
        from qdgset.learn.views import view_cloud

        views = read_views(args.mesh)
        if not 0 <= args.view < len(views):
            raise ConfigError(f"{args.mesh} has views 0 to {len(views) - 1}, not {args.view}")
        t0 = time.perf_counter()
        p = model.score_cloud(*view_cloud(views, args.view), poses, gripper).astype(np.float32)
    else:
        mesh, _ = load_object_mesh(args.mesh)
        t0 = time.perf_counter()
        p = model.score(mesh, poses, gripper).astype(np.float32)
    dt = time.perf_counter() - t0
    np.save(out, p)
    print(f"{len(p):,} poses scored in {dt:.2f} s ({len(p) / max(dt, 1e-9):,.0f} grasps/s); "
          f"mean P(robust) {p.mean():.3f}; wrote {out}" if len(p) else f"no poses; wrote {out}")
    return 0
