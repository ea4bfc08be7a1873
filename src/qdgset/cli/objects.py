"""``qdgset check-mesh MESH...`` (load, check, repair and report) and ``qdgset objects KIND [ROOT]``
(list the objects of a source).

Imports of the mesh modules are made inside the handlers: ``qdgset`` imports every CLI module to
build its parser, and trimesh and scipy would add a second to ``qdgset --help``.
"""

from __future__ import annotations

import argparse
import json
import sys

from qdgset.errors import MeshError


def register(sub) -> None:
    p = sub.add_parser(
        "check-mesh",
        help="load, check and repair meshes and report what was found",
        description="Load each MESH as qdgset would (checks, unit handling, repairs) and report it; "
        "exit status 2 where any fails.",
    )
    p.add_argument("meshes", nargs="+", metavar="MESH")
    p.add_argument("--units", default="m", choices=["m", "cm", "mm", "in", "auto"], help="length unit of the files")
    p.add_argument("--max-faces", type=int, default=None, help="refuse meshes with more faces (default 1,000,000)")
    p.add_argument("--no-repair", action="store_true", help="check only, do not repair")
    p.add_argument("--max-bytes", type=int, default=300_000,
                   help="report whether the mesh needs downsampling below this binary-STL size (default 300000)")
    p.add_argument("--json", action="store_true", help="print one JSON object per mesh")
    p.set_defaults(func=run_check)

    q = sub.add_parser(
        "objects",
        help="list the objects of a source (builtin, folder, ycb, kit, 3dnet, egad, shapenetcore, shapenetsem, graspnet)",
    )
    q.add_argument("kind", metavar="KIND")
    q.add_argument("root", nargs="?", default=None, metavar="ROOT", help="the source's folder (none for builtin)")
    q.add_argument("--names", nargs="+", default=None, help="builtin: names, groups or patterns (default: all)")
    q.add_argument("--limit", type=int, default=None, help="list at most this many")
    q.add_argument("--json", action="store_true", help="print one JSON object per entry")
    q.set_defaults(func=run_list)


def run_check(args: argparse.Namespace) -> int:
    # lazy: see the module docstring
    from qdgset.objects.load import DEFAULT_MAX_FACES, load_object_mesh
    from qdgset.objects.simplify import stl_size_bytes

    failed = 0
    for path in args.meshes:
        try:
            mesh, rep = load_object_mesh(
                path, units=args.units, repair=not args.no_repair, max_faces=args.max_faces or DEFAULT_MAX_FACES
            )
        except MeshError as exc:
            failed += 1
            if args.json:
                print(json.dumps({"path": path, "ok": False, "error": str(exc)}))
            else:
                print(f"FAIL {exc}")
            continue
        size = stl_size_bytes(mesh)
        d = {"ok": True, **rep.to_dict(), "stl_bytes": size, "needs_downsampling": size > args.max_bytes}
        if args.json:
            print(json.dumps(d))
            continue
        ext = " x ".join(f"{e * 100:.1f}" for e in rep.extents)
        done = []
        if rep.units_converted:
            done.append(f"units {rep.units_converted}")
        if rep.merged_vertices:
            done.append(f"merged {rep.merged_vertices} vertices")
        if rep.removed_faces:
            done.append(f"removed {rep.removed_faces} faces")
        if rep.fixed_winding:
            done.append("fixed winding")
        if rep.filled_holes:
            done.append(f"filled holes (+{rep.repair.added_faces} faces)")
        if rep.repair.separate_bodies:
            done.append("kept touching bodies separate")
        print(f"OK   {path}: {rep.faces:,} faces, {ext} cm, {'watertight' if rep.watertight else 'open'}"
              + (f"; {', '.join(done)}" if done else "")
              + (f"; {size / 1000:.0f} kB as STL, above {args.max_bytes / 1000:.0f} kB: will be downsampled"
                 if size > args.max_bytes else ""))
        for w in rep.warnings:
            print(f"     warning: {w}")
    return 2 if failed else 0


def run_list(args: argparse.Namespace) -> int:
    from itertools import islice

    from qdgset.objects.sources import iter_source  # lazy: see the module docstring

    opts = {"names": args.names} if args.names is not None else {}
    entries = iter_source(args.kind, args.root, **opts)
    n = 0
    for e in islice(entries, args.limit):
        n += 1
        if args.json:
            print(json.dumps(e.to_dict()))
        else:
            mass = f"{e.mass:.3f} kg" if e.mass is not None else "-"
            print(f"{e.name}\t{e.category or '-'}\t{mass}\t{e.path}")
    if not args.json:
        print(f"{n} objects", file=sys.stderr)
    return 0
