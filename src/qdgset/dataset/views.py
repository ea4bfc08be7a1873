"""The views file of one object (``views/<name>.h5`` in a dataset, docs/file-format.md, "Views"):
what :func:`qdgset.observe.render_views` made, and the loader a training loop calls
(:func:`load_view`: one view's points, camera, and the object's grasps in that camera's frame with
their labels).

Layout (version 1, root attribute ``qdgset_views``)::

    camera/intrinsics         float64 (4,)       fx, fy, cx, cy (pixels); attrs width, height
    camera/T_object_camera    float64 (V,4,4)    camera pose in the object mesh frame (OpenCV convention)
    image/depth               float32 (V,H,W)    metres, 0 = no return
    points/offsets            int64 (V+1,)       view v's points are rows offsets[v]:offsets[v+1]
    points/camera             float32 (P,3)      partial point cloud, camera frame, metres
    points/normals            float32 (P,3)      the mesh's face normal at each point, camera frame
    points/pixel              int32 (P,2)        (row, col) of each point
    points/sample             int64 (V,K)        optional: a fixed-size subsample (indices within the view)
    attrs                     settings (JSON), object_sha256, grasp_file, code_version

Written atomically like grasp files; a grasp file is never touched, so ACRONYM readers read it
unchanged.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from qdgset import code_version
from qdgset.atomic import atomic_path
from qdgset.dataset.catalog import open_catalog
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.folder import VIEWS_DIR
from qdgset.dataset.graspfile import file_sha256, open_h5, read_grasp_file
from qdgset.objects.load import load_object_mesh
from qdgset.observe.camera import Intrinsics
from qdgset.observe.views import ViewSet, ViewSettings, render_views

VIEWS_VERSION = 1


def write_views(path: str | os.PathLike, views: ViewSet, *, object_sha256: str = "", grasp_file: str = "") -> Path:
    """Write ``views`` to ``path`` atomically (temporary file, fsync, rename); return the path."""
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    gz = {"compression": "gzip", "shuffle": True}
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w", libver="earliest") as f:
            f.attrs.update(qdgset_views=VIEWS_VERSION, settings=views.settings.to_json(), object_sha256=object_sha256,
                           grasp_file=grasp_file, code_version=code_version())
            intr = f.create_dataset("camera/intrinsics", data=views.intrinsics.as_array())
            intr.attrs.update(width=views.intrinsics.width, height=views.intrinsics.height)
            f.create_dataset("camera/T_object_camera", data=views.T_object_camera)
            f.create_dataset("image/depth", data=views.depth, chunks=(1, *views.depth.shape[1:]), **gz)
            f.create_dataset("points/offsets", data=views.offsets)
            for key, arr in (("camera", views.points), ("normals", views.normals), ("pixel", views.pixels)):
                f.create_dataset(f"points/{key}", data=arr, **(gz if len(arr) else {}))
            if views.sample.shape[1]:
                f.create_dataset("points/sample", data=views.sample)
    return path


def read_views(path: str | os.PathLike) -> ViewSet:
    """Read a views file; DatasetError naming the file and the problem."""
    p = Path(path)
    f = open_h5(p)
    try:
        with f:
            if "qdgset_views" not in f.attrs:
                raise DatasetError(f"{p}: not a qdgset views file (no qdgset_views attribute)")
            if int(f.attrs["qdgset_views"]) > VIEWS_VERSION:
                raise DatasetError(f"{p}: views format {int(f.attrs['qdgset_views'])} is newer than this qdgset")
            settings = ViewSettings.from_dict(json.loads(f.attrs["settings"]))
            ds = f["camera/intrinsics"]
            fx, fy, cx, cy = (float(x) for x in ds[()])
            intr = Intrinsics(int(ds.attrs["width"]), int(ds.attrs["height"]), fx, fy, cx, cy)
            T = np.asarray(f["camera/T_object_camera"][()])
            offsets = np.asarray(f["points/offsets"][()])
            out = ViewSet(
                settings=settings, intrinsics=intr, T_object_camera=T, depth=np.asarray(f["image/depth"][()]),
                points=np.asarray(f["points/camera"][()]), normals=np.asarray(f["points/normals"][()]),
                pixels=np.asarray(f["points/pixel"][()]), offsets=offsets,
                sample=np.asarray(f["points/sample"][()]) if "points/sample" in f else np.zeros((len(T), 0), np.int64),
            )
    except DatasetError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise DatasetError(f"{p}: corrupt views file ({type(exc).__name__}: {exc})") from exc
    if len(offsets) != len(T) + 1 or offsets[-1] != len(out.points) or out.depth.shape[0] != len(T):
        raise DatasetError(f"{p}: views file arrays disagree ({len(T)} cameras, {len(offsets)} offsets, "
                           f"{len(out.points)} points, {out.depth.shape[0]} depth images)")
    return out


def views_attrs(path: str | os.PathLike) -> dict[str, Any]:
    """The root attributes of a views file (settings as a dict)."""
    f = open_h5(Path(path))
    with f:
        a = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
    a["settings"] = json.loads(a.get("settings", "{}"))
    return a


def view_sample(grasps_transforms: np.ndarray, views: ViewSet, v: int) -> dict[str, np.ndarray]:
    """One view as a training sample: points (camera and object frame), normals, pixels, the
    camera (K, T_object_camera), the grasps in the camera frame ``inv(T_object_camera) @ T_object_gripper``."""
    T = views.T_object_camera[v]
    pts = views.view_points(v).astype(np.float64)
    s = views.sample[v] if views.sample.shape[1] else None
    return {
        "points_camera": pts,
        "points_object": pts @ T[:3, :3].T + T[:3, 3],
        "normals_camera": views.normals[views.offsets[v]:views.offsets[v + 1]].astype(np.float64),
        "pixels": views.pixels[views.offsets[v]:views.offsets[v + 1]],
        "sample": s,
        "depth": views.depth[v],
        "K": views.intrinsics.matrix,
        "T_object_camera": T,
        "grasps_camera": np.linalg.inv(T)[None] @ np.asarray(grasps_transforms, dtype=np.float64),
    }


def find_views(source: str | os.PathLike, k: int | str = 0) -> tuple[Path, Path, str]:
    """(grasp file, views file, object name) of object ``k`` (an index into the done objects in
    catalog order, or a name) of a dataset folder, or of a grasp file (its views file is
    ``GRASPS.views.h5`` beside it, or ``views/<name>.h5`` in the dataset that holds it)."""
    src = Path(source)
    if not src.exists():
        raise DatasetError(f"{src}: no such dataset folder or grasp file")
    if src.is_dir():
        with open_catalog(src) as cat:
            done = [r for r in cat.objects(status="done")]
            rec = next((r for r in done if r.name == k), None) if isinstance(k, str) else (
                done[k] if -len(done) <= int(k) < len(done) else None)
            if rec is None:
                raise DatasetError(f"{src}: no done object {k!r} ({len(done)} done)")
            views_path = cat.absolute(rec.views_file) if rec.views_file else src / VIEWS_DIR / f"{rec.name}.h5"
            grasp_path, name = cat.absolute(rec.grasp_file), rec.name
    else:
        grasp_path, name = src, src.stem
        views_path = next((c for c in (src.with_name(f"{src.stem}.views.h5"), src.parent.parent / VIEWS_DIR / src.name)
                           if c.is_file()), src.with_name(f"{src.stem}.views.h5"))
    if not views_path.is_file():
        raise DatasetError(f"{views_path}: no views for {name} (render them with `qdgset render`)")
    return grasp_path, views_path, name


def load_view(source: str | os.PathLike, k: int | str = 0, v: int = 0) -> dict[str, Any]:
    """View ``v`` of object ``k`` of a dataset folder or a grasp file (:func:`find_views`):
    :func:`view_sample` plus ``labels`` (the grasp file's label columns) and ``name``."""
    grasp_path, views_path, name = find_views(source, k)
    views = read_views(views_path)
    if not 0 <= int(v) < len(views):
        raise DatasetError(f"{views_path}: no view {v} ({len(views)} views)")
    g = read_grasp_file(grasp_path)
    out = view_sample(g.transforms, views, int(v))
    out.update(labels=dict(g.labels), name=name)
    return out


def render_object_views(root: str | os.PathLike, name: str, mesh_file: str, grasp_file: str | None,
                        settings: ViewSettings, mesh_sha256: str = "") -> dict[str, Any]:
    """Render the views of one dataset object into ``views/<name>.h5`` (atomically) and return the
    catalog columns that record them (``views_file``, ``views``, ``views_sha256``)."""
    root = Path(root)
    mesh, _ = load_object_mesh(root / mesh_file, repair=False)  # stored meshes are repaired already
    views = render_views(mesh, settings)
    rel = f"{VIEWS_DIR}/{name}.h5"
    out = write_views(root / rel, views, object_sha256=mesh_sha256, grasp_file=grasp_file or "")
    return {"views_file": rel, "views": len(views), "views_sha256": file_sha256(out)}


def views_match(path: str | os.PathLike, settings: ViewSettings, mesh_sha256: str) -> bool:
    """True where ``path`` is a readable views file of these settings and this mesh (reuse it)."""
    try:
        a = views_attrs(path)
    except (DatasetError, OSError, ValueError):
        return False
    return a.get("settings") == settings.to_dict() and str(a.get("object_sha256", "")) == str(mesh_sha256)
