"""Datasets: the per-object grasp file, the folder and its SQLite catalog, subset, merge, export and
ACRONYM import. File layout: docs/file-format.md; catalog schema: docs/catalog.md.

This layer imports objects, grippers, sim (to re-label ACRONYM grasps) and the search's result type
(for the run record), never report or pipeline (docs/api.md, "Layers").

Quick use::

    from qdgset.dataset import read_grasp_file, load_dataset_arrays, open_catalog

    g = read_grasp_file("qdgset-out/grasps/mug.h5")   # GraspSet: transforms, labels, obj, run
    g.success_archive().transforms                     # (n,4,4) T_object_gripper with success = 1
    data = load_dataset_arrays("qdgset-out")           # flat arrays over all done objects
    for b in GraspStream("qdgset-out", label="robust").batches(4096):   # larger than memory
        b.transforms, b.labels["quality"], b.object_index
    with open_catalog("qdgset-out") as cat:
        cat.objects(status="done", kind="augmented")   # ObjectRecord rows

Modules:

- :mod:`~qdgset.dataset.grasps` :class:`GraspSet`, grasps in memory (poses, labels, object, run);
- :mod:`~qdgset.dataset.graspfile` reading and (atomically) writing grasp files;
- :mod:`~qdgset.dataset.runrecord` :class:`RunRecord`, the ``run/`` attributes every producer writes;
- :mod:`~qdgset.dataset.views` the camera views file of an object and :func:`load_view`, one training sample;
- :mod:`~qdgset.dataset.catalog` :class:`Catalog` over ``catalog.sqlite``: claim/done/failed, queries;
- :mod:`~qdgset.dataset.schema` the catalog's tables, :class:`ObjectRecord` rows, object-name rules;
- :mod:`~qdgset.dataset.summary` the per-object summaries the catalog stores for the report;
- :mod:`~qdgset.dataset.loaders` a whole dataset for training, as GraspSets or flat arrays;
- :mod:`~qdgset.dataset.iterate` :class:`GraspStream`, a dataset larger than memory, by object or batch;
- :mod:`~qdgset.dataset.folder` :class:`Dataset`, a folder of catalog, ``grasps/`` and ``meshes/``;
- :mod:`~qdgset.dataset.ops` subset and merge into new dataset folders;
- :mod:`~qdgset.dataset.export` export to ACRONYM HDF5, JSON or Zarr;
- :mod:`~qdgset.dataset.dexgraspbench` a hand's grasps as DexGraspBench reads them (``--format dexgraspbench``);
- :mod:`~qdgset.dataset.acronym` read ACRONYM files and import them, optionally re-labelled;
- :mod:`~qdgset.dataset.parallel` per-object work in a process pool, results in order (``--workers``);
- :mod:`~qdgset.dataset.staging` outputs built in a locked partial folder, renamed when complete;
- :mod:`~qdgset.dataset.errors` :class:`DatasetError`.

Every operation on a whole dataset streams, object by object, in memory bounded by the largest
object (docs/scale.md).

Names are imported from their modules on first use (h5py and sqlite load only when needed).
"""

from __future__ import annotations

from qdgset.util import lazy_exports

_EXPORTS = {
    "GraspSet": "grasps",
    "ObjectInfo": "grasps",
    "read_grasp_file": "graspfile",
    "write_grasp_file": "graspfile",
    "read_run_attrs": "graspfile",
    "RunRecord": "runrecord",
    "load_view": "views",
    "read_views": "views",
    "RUN_KEYS": "runrecord",
    "empty_grasp_set": "grasps",
    "labels_from": "grasps",
    "file_sha256": "graspfile",
    "LABEL_KEYS": "grasps",
    "OPTIONAL_LABEL_KEYS": "grasps",
    "REQUIRED_RUN_KEYS": "graspfile",
    "LINEAGE_KEYS": "graspfile",
    "Catalog": "catalog",
    "ObjectRecord": "schema",
    "open_catalog": "catalog",
    "create_catalog": "catalog",
    "load_dataset_grasps": "loaders",
    "load_dataset_arrays": "loaders",
    "GraspStream": "iterate",
    "GraspBatch": "iterate",
    "ObjectArrays": "iterate",
    "iter_objects": "iterate",
    "iter_batches": "iterate",
    "STATUSES": "schema",
    "Dataset": "folder",
    "subset_dataset": "ops",
    "merge_datasets": "ops",
    "export_dataset": "export",
    "read_acronym_file": "acronym",
    "import_acronym": "acronym",
    "sim_relabeler": "acronym",
    "DatasetError": "errors",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
