"""Objects: read a mesh in any common format, check and repair it, shrink it, split it into convex
parts, weigh it, scale it, and enumerate the public object sets. The lowest layer: it imports no
other qdgset package (docs/api.md, "Layers").

Quick use::

    from qdgset.objects import prepare_object, iter_source, augment_mesh

    obj = prepare_object("mug.obj", mass=0.3)         # PreparedObject: mesh, convex parts, COM, inertia
    for entry in iter_source("ycb", "~/data/ycb"):     # ObjectEntry records, nothing loaded yet
        mesh, report = entry.load()                    # metres, checked and repaired
    aug = augment_mesh(obj.mesh, 0, seed=0)            # D = diag(a1, a2, a3) about the box centre

Modules:

- :mod:`~qdgset.objects.load` read meshes (OBJ, STL, PLY, OFF, GLB/glTF, VRML, URDF) in metres,
  checked and repaired;
- :mod:`~qdgset.objects.formats` the formats read, file checks and header sniffers before a parse,
  the parse of one mesh file;
- :mod:`~qdgset.objects.urdf` a URDF's links as one mesh, and the mesh files it names;
- :mod:`~qdgset.objects.vrml` a reader for VRML ``.wrl`` meshes (KIT's format), which trimesh lacks;
- :mod:`~qdgset.objects.repair` make a scan watertight and consistently oriented where possible;
- :mod:`~qdgset.objects.simplify` decimate below a file size (the paper's 300 kB);
- :mod:`~qdgset.objects.decompose` convex parts for the simulator (a hull, or CoACD, cached by content);
- :mod:`~qdgset.objects.prepare` :class:`PreparedObject`: mesh + parts + mass, COM, inertia, friction;
- :mod:`~qdgset.objects.augment` anisotropic scalings of an object (QDGset's augmentation);
- :mod:`~qdgset.objects.rescale` isotropic rescaling of a set to a reference size distribution;
- :mod:`~qdgset.objects.entry` :class:`ObjectEntry`, one object of a source, not loaded;
- :mod:`~qdgset.objects.sources` adapters for YCB, KIT, 3DNet, EGAD, ShapeNet, GraspNet, folders;
- :mod:`~qdgset.objects.builtin` the offline set: procedural shapes and pybullet_data objects.

The names below are imported from their modules on first use, so importing one module of the
package does not import the others.
"""

from __future__ import annotations

from qdgset.util import lazy_exports

_EXPORTS = {
    "prepare_object": "prepare",
    "prepare_augmented": "prepare",
    "PreparedObject": "prepare",
    "DEFAULT_DENSITY": "prepare",
    "DEFAULT_FRICTION": "prepare",
    "load_object_mesh": "load",
    "load_mesh": "load",
    "check_mesh": "load",
    "MeshReport": "load",
    "SUPPORTED_FORMATS": "formats",
    "read_mesh_file": "formats",
    "load_urdf_mesh": "urdf",
    "repair_mesh": "repair",
    "simplify_to_size": "simplify",
    "PAPER_MAX_BYTES": "simplify",
    "convex_parts": "decompose",
    "DecompositionSettings": "decompose",
    "augment_mesh": "augment",
    "augment_object": "augment",
    "augmentation_factors": "augment",
    "augmentation_matrix": "augment",
    "Augmentation": "augment",
    "rescale_to_reference": "rescale",
    "object_size": "rescale",
    "ObjectEntry": "entry",
    "iter_source": "sources",
    "source_kinds": "sources",
    "builtin_objects": "builtin",
    "builtin_names": "builtin",
    "DEFAULT_SET": "builtin",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
