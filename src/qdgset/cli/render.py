"""``qdgset render MESH|GRASPS.h5|DATASET``: camera views of objects (exact depth, mask, partial
point clouds, normals; docs/observations.md), written as views files (layout:
:mod:`qdgset.dataset.views`). A dataset gets ``views/<name>.h5`` for every done object that has
none (``--force``: all), recorded in its catalog; its grasp files are never touched.

Imports of meshes, the ray engine and files are made inside the handler: ``qdgset`` imports every
CLI module to build its parser.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from qdgset.errors import ConfigError, QdgsetError
from qdgset.observe.options import add_view_options, view_settings
from qdgset.paths import check_output_file


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="camera views (depth, mask, partial point clouds) of a mesh, a grasp file or a dataset",
                       description="Render N seeded camera views of objects by exact ray casting (no GPU, no display).")
    p.add_argument("source", metavar="MESH|GRASPS.h5|DATASET", help="a mesh file, a grasp file or a dataset folder")
    add_view_options(p)
    p.add_argument("--force", action="store_true", help="dataset: render again the objects that have views")
    p.add_argument("--out", default=None, help="views file to write (.h5): required for a mesh; "
                   "default for a grasp file: GRASPS.views.h5 beside it; a dataset writes DATASET/views/")
    p.set_defaults(func=run_render)


def run_render(args: argparse.Namespace) -> int:
    settings = view_settings(args)  # every argument is checked before anything is read or written
    src = Path(args.source)
    if not src.exists():
        raise ConfigError(f"{src}: no such mesh, grasp file or dataset")
    t0 = time.perf_counter()
    if src.is_dir():
        return _render_dataset(src, settings, force=args.force, t0=t0)
    if src.suffix.lower() in (".h5", ".hdf5"):
        return _render_grasp_file(src, settings, args.out, t0)
    if args.out is None:
        raise ConfigError("--out VIEWS.h5 is needed to render a mesh")
    from qdgset.dataset.graspfile import file_sha256  # lazy: see the module docstring
    from qdgset.dataset.views import write_views
    from qdgset.objects.load import load_object_mesh
    from qdgset.observe.views import render_views

    out = check_output_file(args.out, suffixes=(".h5", ".hdf5"))
    mesh, _ = load_object_mesh(src)
    views = render_views(mesh, settings)
    write_views(out, views, object_sha256=file_sha256(src))
    _report(src.name, views, time.perf_counter() - t0, out)
    return 0


def _report(name: str, views, elapsed: float, out: Path) -> None:
    pts = int(views.offsets[-1])
    print(f"{name}: {len(views)} views, {pts:,} points ({elapsed:.1f} s); wrote {out}")


def _render_grasp_file(src: Path, settings, out_arg: str | None, t0: float) -> int:
    from qdgset.dataset.graspfile import read_grasp_file  # lazy: see the module docstring
    from qdgset.dataset.views import write_views
    from qdgset.objects.load import load_object_mesh
    from qdgset.observe.views import render_views

    out = check_output_file(out_arg or src.with_name(f"{src.stem}.views.h5"), suffixes=(".h5", ".hdf5"))
    g = read_grasp_file(src)
    mesh_path = g.mesh_path()
    if not mesh_path.is_file():
        raise ConfigError(f"{src}: its mesh {mesh_path} is missing")
    mesh, _ = load_object_mesh(mesh_path)
    if g.obj.scale != 1.0:
        mesh.apply_scale(g.obj.scale)  # the grasps' frame (ACRONYM's object/scale)
    views = render_views(mesh, settings)
    write_views(out, views, object_sha256=g.obj.sha256 or "", grasp_file=src.name)
    _report(src.name, views, time.perf_counter() - t0, out)
    return 0


def _render_dataset(root: Path, settings, *, force: bool, t0: float) -> int:
    from qdgset.dataset.catalog import open_catalog  # lazy: see the module docstring
    from qdgset.dataset.views import render_object_views

    failed: list[str] = []
    done = 0
    with open_catalog(root) as cat:
        todo = [r for r in cat.objects(status="done") if force or not r.views_file]
        if not todo:
            print(f"{root}: every done object has views (--force renders them again)")
            return 0
        for rec in todo:
            try:
                info = render_object_views(root, rec.name, rec.mesh_file, rec.grasp_file, settings, rec.mesh_sha256)
            except QdgsetError as exc:
                failed.append(f"{rec.name}: {exc}")
                continue
            cat.update(rec.name, **info)
            done += 1
    print(f"{root}: rendered {done} of {len(todo)} objects ({settings.views} views each, {time.perf_counter() - t0:.1f} s)")
    if failed:
        more = f" (and {len(failed) - 1} more)" if len(failed) > 1 else ""
        raise ConfigError(f"{len(failed)} of {len(todo)} objects not rendered, nothing else changed: {failed[0]}{more}")
    return 0
