"""``qdgset show-grasp``: a PNG of one grasp (or a few) on its object, for papers and bug reports.

Rendered with matplotlib's 3-D axes (Agg), so it works on any machine without an OpenGL context:
the object mesh and the gripper's convex hulls (the one the file records, ``run/gripper``; the
Panda where none is recorded; docs/grippers.md), open to the stored opening width, or a hand's link
hulls at the joints where the grasp came to rest (:mod:`qdgset.report.shape`), placed at
``T_object_gripper``, go into one shaded ``Poly3DCollection`` (one collection, so that matplotlib
depth-sorts hand and object faces together); a hand whose YAML is not found here is drawn as its
grasp frames, and the caption says so. Two views: for a single grasp, one along the gripper's ``y`` axis (the fingers and their
closing line ``x`` in the image plane) and one oblique; for several grasps, two oblique views.
"""

from __future__ import annotations

import math
import os
import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from qdgset.errors import ConfigError
from qdgset.report.data import ObjectGrasps
from qdgset.report.figures import decimate, new_figure
from qdgset.report.glyph import colormap, quality_colors, transform_points

OBJECT_RGB = np.array([0.72, 0.76, 0.84])
LIGHT = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


#: Two grasps drawn together differ by at least this pad-centre distance (m) or approach angle
#: (rad), so that ``--best K`` shows K distinguishable hands, not K copies on top of each other.
DISTINCT_PAD_M = 0.015
DISTINCT_ANGLE_RAD = math.radians(30.0)


def default_indices(g: ObjectGrasps, k: int = 1) -> list[int]:
    """The ``k`` best grasps: robust first, then by quality, then success (ties by row); for
    ``k`` > 1 each next one is the best that differs from those chosen (pad centre at least
    :data:`DISTINCT_PAD_M` away or approach at least :data:`DISTINCT_ANGLE_RAD` apart), falling back
    to the next best where no such grasp is left."""
    tcp_z = g.shapes.tcp_z
    labels = g.grasps.labels
    n = len(g.grasps)
    if n == 0:
        raise ConfigError(f"object {g.name!r} has no grasps to show")
    q = np.nan_to_num(labels["quality"].astype(float), nan=-1.0)
    key = np.lexsort((np.arange(n), -q, -labels["robust"].astype(int), -labels["success"].astype(int)))
    if k <= 1:
        return [int(i) for i in key[:k]]
    T = g.grasps.transforms
    approach = T[:, :3, 2]
    pad = T[:, :3, 3] + tcp_z * approach
    chosen: list[int] = []
    for i in key:
        if len(chosen) >= k:
            break
        if all(np.linalg.norm(pad[i] - pad[j]) >= DISTINCT_PAD_M
               or math.acos(float(np.clip(approach[i] @ approach[j], -1, 1))) >= DISTINCT_ANGLE_RAD for j in chosen):
            chosen.append(int(i))
    for i in key:  # not enough distinct grasps: the next best
        if len(chosen) >= k:
            break
        if int(i) not in chosen:
            chosen.append(int(i))
    return chosen


def check_indices(g: ObjectGrasps, indices: Sequence[int]) -> list[int]:
    n = len(g.grasps)
    out = []
    for i in indices:
        i = int(i)
        j = i + n if i < 0 else i
        if not 0 <= j < n:
            raise ConfigError(f"grasp index {i} is out of range: {g.name} has {n} grasps (0..{n - 1})")
        out.append(j)
    return out


def _shade(vertices: np.ndarray, faces: np.ndarray, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tri = vertices[faces]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    lam = 0.35 + 0.65 * np.abs(nrm @ LIGHT)
    rgb = np.broadcast_to(np.asarray(rgb, float), (len(faces), 3))
    return tri, np.clip(rgb * lam[:, None], 0, 1)


def _view_of(direction: np.ndarray) -> tuple[float, float]:
    """matplotlib (elev, azim) in degrees of a camera looking from ``direction`` towards the centre."""
    d = np.asarray(direction, float)
    d = d / max(np.linalg.norm(d), 1e-12)
    return math.degrees(math.asin(np.clip(d[2], -1, 1))), math.degrees(math.atan2(d[1], d[0]))


def _upright_roll(ax, elev: float, azim: float, segment: tuple[np.ndarray, np.ndarray]) -> float:
    """The view roll (degrees) that shows ``segment`` (hand base -> approach) pointing up the image."""
    from mpl_toolkits.mplot3d import proj3d

    a, b = (np.asarray(p, float) for p in segment)
    best, best_roll = -2.0, 0.0
    for roll in range(0, 360, 5):
        ax.view_init(elev=elev, azim=azim, roll=roll)
        M = ax.get_proj()
        xa, ya, _ = proj3d.proj_transform(*a, M)
        xb, yb, _ = proj3d.proj_transform(*b, M)
        v = np.array([xb - xa, yb - ya])
        up = v[1] / max(np.linalg.norm(v), 1e-12)
        if up > best:
            best, best_roll = up, float(roll)
    return best_roll


def _few_ticks(ax, centre: np.ndarray, half: float) -> None:
    """Three ticks per axis, labelled in centimetres: the default ticks in metres (``0.025``,
    ``0.050``, ...) overlap each other on 3-D axes a few centimetres wide."""
    for k, axis in enumerate((ax.xaxis, ax.yaxis, ax.zaxis)):
        lo, hi = centre[k] - half, centre[k] + half
        ticks = np.linspace(lo + 0.2 * (hi - lo), hi - 0.2 * (hi - lo), 3)
        axis.set_ticks(ticks, [f"{100 * t:.1f}" for t in ticks])
    ax.set_xlabel("x (cm)", fontsize=8, labelpad=2)
    ax.set_ylabel("y (cm)", fontsize=8, labelpad=2)
    ax.set_zlabel("z (cm)", fontsize=8, labelpad=2)
    ax.tick_params(labelsize=7, pad=0)


def _grasp_caption(g: ObjectGrasps, i: int) -> str:
    lab = g.grasps.labels
    q = float(lab["quality"][i])
    qs = "not measured" if not math.isfinite(q) else f"{q:.2f}"
    return (f"#{i}: valid {int(lab['valid'][i])}, touched {int(lab['touched'][i])}, success {int(lab['success'][i])}, "
            f"fitness {int(lab['fitness'][i])}, robust {int(lab['robust'][i])}, quality {qs}")


def render_grasps(g: ObjectGrasps, indices: Sequence[int] | None, out: str | os.PathLike, *,
                  max_faces: int = 6000, dpi: int = 120) -> Path:
    """Draw grasps ``indices`` (default: the best one) of an object into the PNG ``out``."""
    out = Path(out)
    if out.parent and not out.parent.exists():
        raise ConfigError(f"{out.parent}: no such folder for the PNG")
    fig = grasp_figure(g, indices, max_faces=max_faces)
    fig.savefig(out, dpi=dpi, format="png")
    return out


def grasp_figure(g: ObjectGrasps, indices: Sequence[int] | None, *, max_faces: int = 6000):
    """The figure :func:`render_grasps` saves."""
    idx = check_indices(g, indices) if indices else default_indices(g)
    if len(idx) > 50:
        raise ConfigError(f"{len(idx)} grasps asked for; show-grasp draws at most 50 (use `qdgset view` for more)")
    T = g.grasps.transforms[idx]
    q = g.grasps.labels["quality"][idx].astype(float)
    colors = quality_colors(q)
    ov, of = decimate(g.vertices, g.faces, max_faces)
    tris, cols = [], []
    t, c = _shade(ov, of, OBJECT_RGB)
    tris.append(t)
    cols.append(c)
    lines, line_cols = [], []
    for k in range(len(idx)):
        shape = g.shapes.shape(idx[k])
        for part in shape.parts:
            vw = transform_points(T[k:k + 1], part.vertices)[0]
            rgb = colors[k] if part.body else 0.6 * colors[k] + 0.4 * np.array([0.2, 0.2, 0.2])
            t, c = _shade(vw, part.faces, rgb)
            tris.append(t)
            cols.append(c)
        if not shape.parts:  # nothing solid to draw (a hand not found here): its line drawing
            lines.append(transform_points(T[k:k + 1], shape.segments)[0])
            line_cols.append(np.repeat(colors[k][None], len(shape.segments), axis=0))
    tris = np.concatenate(tris)
    cols = np.concatenate(cols)
    pts = np.concatenate([tris.reshape(-1, 3)] + [seg.reshape(-1, 3) for seg in lines])
    centre = 0.5 * (pts.min(0) + pts.max(0))
    half = 0.5 * float((pts.max(0) - pts.min(0)).max()) * 1.02

    if len(idx) == 1:
        R = T[0, :3, :3]
        views = [(_view_of(R[:, 1]), "side view (along the gripper's y axis)"),
                 (_view_of(0.75 * R[:, 0] + 0.55 * R[:, 1] - 0.35 * R[:, 2]), "oblique view")]
        up = (T[0, :3, 3], T[0, :3, 3] + R[:, 2])
    else:
        views = [((25.0, -60.0), "oblique view"), ((15.0, 30.0), "oblique view, turned")]
        up = None

    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    fig = new_figure(12, 6.2)
    for n, ((elev, azim), title) in enumerate(views):
        ax = fig.add_subplot(1, 2, n + 1, projection="3d")
        ax.add_collection3d(Poly3DCollection(tris, facecolors=cols, edgecolors="none", linewidths=0))
        if lines:
            ax.add_collection3d(Line3DCollection(np.concatenate(lines), colors=np.concatenate(line_cols), linewidths=2))
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim, roll=_upright_roll(ax, elev, azim, up) if up else 0.0)
        _few_ticks(ax, centre, half)
        ax.set_title(title, fontsize=10)
    head = f"{g.name}: grasp {idx[0]}" if len(idx) == 1 else f"{g.name}: {len(idx)} grasps"
    fig.suptitle(head + " (object mesh frame; hand colour = quality)", fontsize=11)
    caption = _grasp_caption(g, idx[0]) if len(idx) == 1 else "grasps " + ", ".join(str(i) for i in idx[:20]) + (
        " ..." if len(idx) > 20 else "")
    if g.shapes.note:
        caption += "\n" + "\n".join(textwrap.wrap(g.shapes.note, 150))
    fig.text(0.5, 0.01, caption, ha="center", fontsize=9)
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    cb = fig.colorbar(ScalarMappable(norm=Normalize(0, 1), cmap=colormap()), ax=fig.axes, shrink=0.6, pad=0.02)
    cb.set_label("grasp quality (DR success fraction, 0-1; grey: not measured)")
    return fig
