"""``qdgset bench render``: camera views per second and points per second of the exact renderer
(docs/observations.md, "Speed"), per object, on one core.

Objects as in the other benches (``--objects``: YCB keys such as ``ycb_mug``, ``ycb``, ``builtin``,
``pybullet_mug``, ``acronym``, or ``PATH``); the default is the YCB mug, or pybullet_data's mug where
the YCB folder is absent. Each object is rendered ``--repeat`` times with ``--views`` views (the
ray engine is built once per object, as a dataset render does; its build time is printed apart).

Imports of meshes and the renderer are made inside the functions that need them: ``qdgset``
imports every ``qdgset.bench`` module when it builds its parser.
"""

from __future__ import annotations

import argparse
import json
import time

from qdgset.bench.objects import bench_objects, ycb_dir
from qdgset.observe.options import add_view_options, view_settings


def register(sub) -> None:
    p = sub.add_parser("render", help="camera views/s and points/s of the exact renderer (one core)")
    p.add_argument("--objects", default=None, help="comma-separated objects (default: ycb_mug, else pybullet_mug)")
    p.add_argument("--repeat", type=int, default=3, help="renders of the views per object, best kept (default 3)")
    p.add_argument("--json", default=None, metavar="FILE", help="also write the figures as JSON")
    add_view_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import trimesh

    from qdgset.objects.load import load_object_mesh  # lazy: see the module docstring
    from qdgset.observe.raycast import Raycaster
    from qdgset.observe.views import render_views

    settings = view_settings(args)
    names = args.objects.split(",") if args.objects else (
        ["ycb_mug"] if (ycb_dir() / "025_mug.stl").is_file() else ["pybullet_mug"])
    rows = []
    for name, mesh, _mass in bench_objects(names):
        m = mesh if isinstance(mesh, trimesh.Trimesh) else load_object_mesh(mesh)[0]  # URDFs too
        t0 = time.perf_counter()
        rc = Raycaster(m)
        build = time.perf_counter() - t0
        best = float("inf")
        for _ in range(max(1, args.repeat)):
            t0 = time.perf_counter()
            views = render_views(m, settings, raycaster=rc)
            best = min(best, time.perf_counter() - t0)
        pts = int(views.offsets[-1])
        rows.append({"object": name, "faces": int(len(m.faces)), "views": len(views), "seconds": best,
                     "views_per_s": len(views) / best, "points_per_s": pts / best, "points_per_view": pts / len(views),
                     "build_s": build})
    print(f"bench render: {settings.width}x{settings.height}, fov {settings.fov:g} deg, fill {settings.fill:g}, "
          f"noise {settings.noise.kind}, {settings.views} views, best of {max(1, args.repeat)}, one core")
    print(f"{'object':<22} {'faces':>8} {'views/s':>9} {'Mpoints/s':>10} {'points/view':>12} {'build s':>8}")
    for r in rows:
        print(f"{r['object']:<22} {r['faces']:>8,} {r['views_per_s']:>9.1f} {r['points_per_s'] / 1e6:>10.2f} "
              f"{r['points_per_view']:>12,.0f} {r['build_s']:>8.3f}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"settings": settings.to_dict(), "objects": rows}, fh, indent=2)
    return 0
