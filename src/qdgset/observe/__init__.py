"""Observe: what a camera sees of an object. Exact depth images by ray casting (Embree, CPU, no
display), masks, partial point clouds in the camera and mesh frames, normals, seeded sensor noise
and fixed-size subsamples, for N seeded viewpoints (docs/observations.md). Imports objects-level
geometry only (trimesh, embreex); the dataset layer stores the views (docs/api.md, "Layers").

Quick use::

    import trimesh
    from qdgset.observe import ViewSettings, render_views

    views = render_views(trimesh.load("mug.obj"), ViewSettings(views=8, width=640, height=480, fov=60))
    views.depth[0], views.T_object_camera[0], views.view_points(0)   # (H,W) m, camera pose, (n,3)

Modules:

- :mod:`~qdgset.observe.camera` :class:`Intrinsics`, :func:`look_at`, viewpoint directions (OpenCV convention);
- :mod:`~qdgset.observe.raycast` :class:`Raycaster`, one mesh's exact depth images;
- :mod:`~qdgset.observe.noise` :class:`NoiseModel`, seeded depth noise, dropout and quantisation;
- :mod:`~qdgset.observe.views` :class:`ViewSettings`, :func:`render_views`, point subsampling;
- :mod:`~qdgset.observe.options` the command-line options of view settings.
"""

from __future__ import annotations

from qdgset.util import lazy_exports

_EXPORTS = {
    "Intrinsics": "camera",
    "look_at": "camera",
    "Raycaster": "raycast",
    "NoiseModel": "noise",
    "ViewSettings": "views",
    "ViewSet": "views",
    "render_views": "views",
    "farthest_points": "views",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
