"""qdgset.pipeline: whole-dataset jobs (``qdgset generate``) and the executors they run on.

- :mod:`~qdgset.pipeline.config`: the TOML/YAML job description and the built-in default job;
- :mod:`~qdgset.pipeline.objects`: enumerate sources, prepare meshes and augmentations;
- :mod:`~qdgset.pipeline.tasks`: the worker tasks (search a core object, bootstrap an augmentation);
- :mod:`~qdgset.pipeline.transfer`: how a core grasp is carried onto an augmented object;
- :mod:`~qdgset.pipeline.executors`: in-process, local processes, Dask distributed;
- :mod:`~qdgset.pipeline.runner`: the driver (catalog, resume, exactly-once, run summary).

See ``README.md`` in this folder for the cluster (Dask, SLURM) recipe. Imports here stay light
(no numpy) so that spawned workers start with their thread settings in place.
"""

from __future__ import annotations


def generate(*args, **kwargs):
    """See :func:`qdgset.pipeline.runner.generate`."""
    from qdgset.pipeline.runner import generate as _generate

    return _generate(*args, **kwargs)


__all__ = ["generate"]
