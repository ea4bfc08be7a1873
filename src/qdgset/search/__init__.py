"""QDG-6DoF grasp search (docs/method.md): genome spaces, the voxel archive, emitters, the loop, baselines.

Quick use::

    from qdgset.objects.prepare import prepare_object
    from qdgset.sim.trial import Evaluator
    from qdgset.search import build_search

    ev = Evaluator(prepare_object("mug.stl", mass=0.118))
    result = build_search("contact-me-scs", ev, budget=20_000, seed=0).run()
    result.archive.stats()            # filled / successful / robust voxels, QD score
    rows = result.elite_rows()        # the success archive, as rows of result.samples
    result.samples["poses"][rows]     # (n,4,4) T_object_gripper

Modules (layers: this package imports objects, grippers, sim and learn, never dataset):

- :mod:`~qdgset.search.geometry` surface samples, frames, batched ray casts;
- :mod:`~qdgset.search.spaces` genome → pose maps (contact, approach, antipodal, raw);
- :mod:`~qdgset.search.archive` the 1 cm wrist-voxel grid and its insertion rules;
- :mod:`~qdgset.search.emitters` parent selection, Gaussian/random/sampler emitters, bandit scheduler;
- :mod:`~qdgset.search.baselines` uniform, surface-normal, antipodal and polar samplers;
- :mod:`~qdgset.search.loop` the ask/evaluate/tell loop, budget accounting, re-trial policies;
- :mod:`~qdgset.search.records` the loop's settings, counters, sample log and :class:`SearchResult`;
- :mod:`~qdgset.search.methods` named methods and :func:`build_search`;
- :mod:`~qdgset.search.prior` the learned bootstrap: a grasp model picks generation 0 (docs/learning.md).
"""

from qdgset.search.archive import ArchiveStats, GridArchive
from qdgset.search.loop import LoopSettings, Search, SearchResult
from qdgset.search.methods import DEFAULT_METHOD, METHODS, REFERENCE_METHOD, build_search, get_method, run_search
from qdgset.search.spaces import SPACES, GenomeSpace, make_space

__all__ = [
    "ArchiveStats",
    "DEFAULT_METHOD",
    "GenomeSpace",
    "GridArchive",
    "LoopSettings",
    "METHODS",
    "REFERENCE_METHOD",
    "SPACES",
    "Search",
    "SearchResult",
    "build_search",
    "get_method",
    "make_space",
    "run_search",
]
