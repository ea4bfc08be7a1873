"""Inspection commands: ``report`` (figures + HTML page), ``view`` (interactive 3-D viewer),
``show-grasp`` (a PNG of grasps on their object).

Imports of the report, the viewer and the files are made inside the handlers: ``qdgset`` imports
every CLI module to build its parser, and matplotlib, viser, trimesh and h5py would add seconds to
``qdgset --help``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from qdgset.errors import ConfigError
from qdgset.paths import check_output_dir, check_output_file


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "report",
        help="write figures and a self-contained HTML page about a dataset",
        description="Write PNG figures (objects per source, core/augmented share, object sizes before/after "
        "rescaling, grasps per object, quality and hold estimates core vs augmented, transfer success, sample "
        "efficiency, per-object archive maps; for objects searched with a multi-finger hand, the hand drawn at its "
        "best grasps) and one HTML page embedding them (no network needed to open it).",
    )
    p.add_argument("dataset", metavar="DATASET", type=Path)
    p.add_argument("--out", type=Path, metavar="DIR", help="output folder (default DATASET/report)")
    p.add_argument("--transfer-threshold", type=int, default=None, metavar="N",
                   help="successful grasps an augmented object needs for its transfer to count as successful "
                   "(default: the threshold the dataset's run recorded, else 500 as in the paper)")
    p.add_argument("--max-archives", type=int, default=12, metavar="K",
                   help="per-object archive maps to draw (default 12; 0 for none)")
    p.add_argument("--quiet", action="store_true", help="print only the HTML path")
    p.set_defaults(func=cmd_report)

    p = subparsers.add_parser(
        "view",
        help="interactive 3-D view of an object and its grasps in the browser",
        description="Serve an interactive page (viser) showing the object and its grasps as gripper markers "
        "coloured by quality (a hand's file: the hand's link outlines where its joints came to rest), with filters "
        "and a screenshot button. DATASET is a dataset folder (then name the OBJECT) or a grasp file.",
    )
    p.add_argument("dataset", metavar="DATASET", help="dataset folder or grasp file (.h5)")
    p.add_argument("object", metavar="OBJECT", nargs="?", help="object name (with a dataset folder)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8080, metavar="P", help="port (default 8080; taken: the next free one)")
    p.add_argument("--max", type=int, default=500, dest="max_grasps", metavar="N",
                   help="show at most N grasps (a fixed random subsample; default 500)")
    p.add_argument("--robust-only", action="store_true", help="show only robust grasps")
    p.add_argument("--min-quality", type=float, default=None, metavar="Q",
                   help="show only grasps whose measured quality is at least Q (0-1)")
    p.add_argument("--failures", action="store_true", help="also show grasps that did not succeed (grey)")
    p.add_argument("--gripper", default=None,
                   help="draw this gripper or hand YAML (default: the one the file records; the Panda where none)")
    p.add_argument("--screenshot-dir", type=Path, default=None, metavar="DIR",
                   help="where the screenshot button saves PNGs (default: the current folder)")
    p.add_argument("--camera-view", type=int, default=None, metavar="V",
                   help="also show rendered camera view V: its point cloud (object frame) and camera (qdgset render)")
    p.set_defaults(func=cmd_view)

    p = subparsers.add_parser(
        "show-grasp",
        help="render grasps on their object to a PNG (offscreen, no OpenGL needed)",
        description="Draw one grasp (or a few) with the gripper's hulls (the file's; the Panda by default; a hand's "
        "file: the hand's links where its joints came to rest) on the object mesh, two views, into a "
        "PNG. GRASPS is a grasp file, or a dataset folder followed by an object name. Without --index, the best "
        "grasp (robust, highest quality) is shown.",
    )
    p.add_argument("grasps", metavar="GRASPS", help="grasp file (.h5) or dataset folder")
    p.add_argument("object", metavar="OBJECT", nargs="?", help="object name (with a dataset folder)")
    p.add_argument("--index", type=int, nargs="+", metavar="I", help="grasp rows to draw (negative: from the end)")
    p.add_argument("--best", type=int, metavar="K", help="draw the K best grasps instead")
    p.add_argument("--out", type=Path, metavar="PNG", help="output file (default ./<object>_grasp<I>.png)")
    p.add_argument("--gripper", default=None,
                   help="draw this gripper or hand YAML (default: the one the file records; the Panda where none)")
    p.set_defaults(func=cmd_show_grasp)


def cmd_report(args: argparse.Namespace) -> int:
    from qdgset.report.build import build_report  # lazy: see the module docstring

    if args.max_archives < 0:
        raise ConfigError(f"--max-archives must be >= 0, got {args.max_archives}")
    if args.out is not None:
        check_output_dir(args.out, create=False)
    t0 = time.perf_counter()
    log = None if args.quiet else (lambda m: print(f"qdgset report: {m}", file=sys.stderr))
    path = build_report(args.dataset, args.out, transfer_threshold=args.transfer_threshold,
                        max_archives=args.max_archives, log=log)
    if not args.quiet:
        n = len(list(path.parent.glob("*.png")))
        print(f"qdgset report: {n} figures in {path.parent} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    print(path)
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    # lazy (see the module docstring); viser is an optional extra, imported by the viewer
    from qdgset.report.viewer import serve_forever, start_viewer

    v = start_viewer(args.dataset, args.object, host=args.host, port=args.port, max_grasps=args.max_grasps,
                     robust_only=args.robust_only, min_quality=args.min_quality, include_failures=args.failures,
                     screenshot_dir=args.screenshot_dir, verbose=False, gripper=args.gripper,
                     camera_view=args.camera_view)
    serve_forever(v)
    return 0


def cmd_show_grasp(args: argparse.Namespace) -> int:
    # lazy: see the module docstring
    from qdgset.report.data import load_object
    from qdgset.report.render import check_indices, default_indices, render_grasps

    if args.index and args.best:
        raise ConfigError("give either --index or --best, not both")
    g = load_object(args.grasps, args.object)
    if args.gripper is not None:
        from qdgset.grippers.hand import load_any_gripper  # lazy: see the module docstring

        g.gripper = load_any_gripper(args.gripper)  # overrides the file's record
    if args.best is not None:
        if args.best < 1:
            raise ConfigError(f"--best must be at least 1, got {args.best}")
        idx = default_indices(g, args.best)
    elif args.index:
        idx = check_indices(g, args.index)
    else:
        idx = default_indices(g)
    out = args.out
    if out is None:
        tag = f"grasp{idx[0]}" if len(idx) == 1 else f"{len(idx)}grasps"
        out = Path.cwd() / f"{g.name}_{tag}.png"
    out = check_output_file(out, suffixes=(".png",))
    path = render_grasps(g, idx, out)
    print(path)
    return 0
