"""qdgset.pipeline: whole-dataset jobs (``qdgset generate``) and the executors they run on.

The layer above dataset and report (docs/api.md, "Layers"): it may use every layer below it;
only bench and cli import it.

Quick use::

    from qdgset.pipeline import generate, load_config, default_config

    summary = generate(default_config(), "qdgset-out", workers=2)   # resumable: run it again after a kill
    summary = generate(load_config("job.toml"), "/scratch/big", scheduler="tcp://head:8786")

Modules:

- :mod:`~qdgset.pipeline.config`: the TOML/YAML job description and the built-in default job;
- :mod:`~qdgset.pipeline.registration`: enumerate sources, prepare meshes and augmentations;
- :mod:`~qdgset.pipeline.seeds`: per-object seeds from the master seed and the object's name;
- :mod:`~qdgset.pipeline.searching`: the search layer as the pipeline uses it (one object, its rows);
- :mod:`~qdgset.pipeline.objecttask`: one object's task, typed (:class:`ObjectTask`, :class:`TaskSettings`);
- :mod:`~qdgset.pipeline.training`: ``qdgset train``, a grasp model learned from datasets (split by object);
- :mod:`~qdgset.pipeline.tasks`: the worker tasks (search a core object, bootstrap an augmentation);
- :mod:`~qdgset.pipeline.bootstrap`: how a core grasp is carried onto an augmented object;
- :mod:`~qdgset.pipeline.executors`: in-process, local processes, Dask distributed;
- :mod:`~qdgset.pipeline.taskloop`: the driver's one loop over an executor (submit, collect, resubmit lost tasks);
- :mod:`~qdgset.pipeline.progress`: the one-line progress display;
- :mod:`~qdgset.pipeline.runner`: the driver (catalog, resume, exactly-once);
- :mod:`~qdgset.pipeline.lock`: one driver per dataset folder;
- :mod:`~qdgset.pipeline.summary`: ``run_summary.json`` and the report after a run.

See ``README.md`` in this folder for the cluster (Dask, SLURM) recipe. Imports here stay light
(no numpy: the names below are imported on first use) so that spawned workers start with their
thread settings in place.
"""

from __future__ import annotations

from qdgset.util import lazy_exports

_EXPORTS = {
    "generate": "runner",
    "GenerateConfig": "config",
    "SourceSpec": "config",
    "default_config": "config",
    "load_config": "config",
    "parse_config": "config",
    "object_seed": "seeds",
    "train_model": "training",
    "transfer_poses": "bootstrap",
    "transfer_summary": "bootstrap",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
