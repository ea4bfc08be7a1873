"""The command-line options of view settings, shared by ``qdgset render`` and ``qdgset bench render``
(docs/observations.md)."""

from __future__ import annotations

import argparse

from qdgset.errors import ConfigError
from qdgset.observe.noise import NoiseModel
from qdgset.observe.views import ViewSettings


def add_view_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--views", type=int, default=8, metavar="N", help="views per object (default 8)")
    p.add_argument("--width", type=int, default=640, help="image width, pixels (default 640)")
    p.add_argument("--height", type=int, default=480, help="image height, pixels (default 480)")
    p.add_argument("--fov", type=float, default=60.0, metavar="DEG", help="horizontal field of view (default 60)")
    p.add_argument("--intrinsics", default=None, metavar="fx,fy,cx,cy", help="pixels; instead of --fov")
    p.add_argument("--distance", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="camera distance range, m (default: from --fill)")
    p.add_argument("--fill", type=float, default=0.6, help="share of the image's smaller side the object spans (default 0.6)")
    p.add_argument("--hemisphere", action="store_true", help="cameras on the upper hemisphere (z >= 0 of the mesh frame) only")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the viewpoints and the noise (default 0)")
    p.add_argument("--noise", default="none", metavar="MODEL",
                   help="sensor noise: none (default), kinect, or kinect:PARAM=VALUE,... (docs/observations.md)")
    p.add_argument("--points", type=int, default=0, metavar="K", help="also store K subsampled points per view (default 0: none)")
    p.add_argument("--sampler", choices=["fps", "voxel"], default="fps", help="subsampling (default fps: farthest point)")


def view_settings(args: argparse.Namespace):
    """The :class:`~qdgset.observe.views.ViewSettings` of the command line (ConfigError on bad values)."""
    intr = None
    if args.intrinsics:
        try:
            intr = tuple(float(x) for x in args.intrinsics.split(","))
        except ValueError as exc:
            raise ConfigError(f"--intrinsics {args.intrinsics!r}: expected four numbers fx,fy,cx,cy") from exc
        if len(intr) != 4:
            raise ConfigError(f"--intrinsics {args.intrinsics!r}: expected four numbers fx,fy,cx,cy")
    return ViewSettings(views=args.views, width=args.width, height=args.height, fov=args.fov, intrinsics=intr,
                        distance=None if args.distance is None else tuple(args.distance), fill=args.fill,
                        hemisphere=args.hemisphere, seed=args.seed, noise=NoiseModel.parse(args.noise),
                        points=args.points, sampler=args.sampler)
