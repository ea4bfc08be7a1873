"""qdgset.report: figures and an offline HTML page about a dataset, an interactive 3-D viewer, and
offscreen PNGs of grasps on their objects.

Quick use::

    from qdgset.report import build_report, load_object, render_grasps

    build_report("qdgset-out")                         # the figures and index.html of a dataset
    g = load_object("qdgset-out", "mug")               # its mesh and grasps
    render_grasps(g, None, "mug.png")                  # the best grasp drawn on the object

- :func:`build_report` (``qdgset report``): PNG figures and a self-contained ``index.html``.
- :func:`start_viewer` (``qdgset view``): a viser server showing an object and its grasps.
- :func:`render_grasps` (``qdgset show-grasp``): matplotlib 3-D rendering, no OpenGL needed.
- :func:`load_object`: an object's mesh and grasps, as the viewer and ``show-grasp`` read them.

Modules: :mod:`~qdgset.report.build` (the page), :mod:`~qdgset.report.figures` (the figures),
:mod:`~qdgset.report.data` (what is read from a dataset), :mod:`~qdgset.report.history`
(per-generation search history), :mod:`~qdgset.report.glyph` (gripper line glyphs),
:mod:`~qdgset.report.gripper_figure` (a gripper spec open and shut, for ``qdgset gripper check``),
:mod:`~qdgset.report.hand_figure` (a hand open and closed per synergy, the same for a hand),
:mod:`~qdgset.report.shape` (what is drawn of a grasp: a gripper's glyph and hulls, or a hand at its
grasp's joints; every drawing of a grasp goes through it),
:mod:`~qdgset.report.viewer` and :mod:`~qdgset.report.render`.

Layer: above dataset (docs/api.md, "Layers"); it reads datasets and does not import search or
pipeline. Names are imported on first use: ``qdgset report`` need not import viser,
nor ``qdgset view`` matplotlib's 3-D toolkit.
"""

from __future__ import annotations

from qdgset.util import lazy_exports

_EXPORTS = {
    "build_report": "build",
    "start_viewer": "viewer",
    "render_grasps": "render",
    "load_object": "data",
}
__all__ = ["build_report", "start_viewer", "render_grasps", "load_object"]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
