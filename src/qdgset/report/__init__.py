"""qdgset.report: figures and an offline HTML page about a dataset, an interactive 3-D viewer, and
offscreen PNGs of grasps on their objects.

- :func:`build_report` (``qdgset report``): PNG figures and a self-contained ``index.html``.
- :func:`start_viewer` (``qdgset view``): a viser server showing an object and its grasps.
- :func:`render_grasps` (``qdgset show-grasp``): matplotlib 3-D rendering, no OpenGL needed.

This is the top layer: it may import every other layer, none imports it.
"""

from __future__ import annotations

from typing import Any

__all__ = ["build_report", "start_viewer", "render_grasps", "load_object"]


def __getattr__(name: str) -> Any:  # lazy: `qdgset report` need not import viser, nor `view` matplotlib's 3-D
    if name == "build_report":
        from qdgset.report.build import build_report

        return build_report
    if name == "start_viewer":
        from qdgset.report.viewer import start_viewer

        return start_viewer
    if name == "render_grasps":
        from qdgset.report.render import render_grasps

        return render_grasps
    if name == "load_object":
        from qdgset.report.data import load_object

        return load_object
    raise AttributeError(name)
