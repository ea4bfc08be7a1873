"""The pipeline's use of the search layer: method names, one search, its result as a grasp set.

Methods are those of :mod:`qdgset.search.methods` (``contact-me-scs``, ``contact-me-rand``,
``SPACE-random``, the baseline samplers, ``default`` = the search layer's chosen default). A config
names one; the pipeline stores the resolved name so a dataset never depends on what ``default``
means in a later version.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from qdgset.search.methods import build_search, get_method
from qdgset.search.records import SearchResult
from qdgset.sim.engine import TrialEngine


def check_method(name: str) -> str:
    """The resolved method name (``default`` → the search layer's default); ConfigError if unknown."""
    return get_method(name).name


def search_result_grasps(result: SearchResult, *, keep: str = "archive+negatives") -> dict[str, Any]:
    """Rows of a search's result for a grasp file: ``transforms`` (N,4,4), ``labels`` {key: (N,)},
    ``genomes`` (N,G) or None. ``keep``: ``archive`` (the success archive: one elite per successful
    voxel), ``archive+negatives`` (plus every simulated non-success, ACRONYM-style labelled
    negatives) or ``all`` (every simulated sample). The run record is
    :func:`qdgset.dataset.runrecord.search_record`.
    """
    rows = result.output_rows(keep)
    s = result.samples
    labels = {k: np.asarray(v)[rows] for k, v in s["labels"].items()}
    genomes = s["genomes"][rows] if s["genomes"].shape[1] else None
    return {"transforms": np.asarray(s["poses"])[rows], "labels": labels, "genomes": genomes}


def run_object_search(
    evaluator: TrialEngine,
    method: str,
    *,
    budget: int,
    seed: int,
    batch_size: int = 500,
    robust_k: int | None = None,
    initial_poses: np.ndarray | None = None,
    initial_genomes: np.ndarray | None = None,
    stop_after_initial: bool = False,
    continue_budget: int = 0,
    final_dr: int = 0,
    progress: Any = None,
    offspring_filter: Any = None,
) -> SearchResult:
    """Run one search (a bootstrapped one with ``initial_poses``) and return the SearchResult.

    With ``initial_poses`` and ``stop_after_initial``, the search evaluates exactly those poses as
    its initial population and stops (QDGset's bootstrapping). With ``initial_poses`` and
    ``continue_budget`` > 0 it goes on searching for that many more simulated trials. ``final_dr`` > 0
    re-labels every elite of the final success archive with that many re-trials (its quality is then
    the fraction of ``final_dr`` re-trials held). ``progress`` is called with each generation's
    report (:class:`qdgset.search.loop.GenerationReport`). ``initial_genomes`` (a learned prior's
    choice, :func:`qdgset.search.prior.prior_population`) are generation 0 of a search from scratch;
    ``offspring_filter(scheduler) -> scheduler`` wraps its scheduler (:class:`qdgset.search.prior.PriorFilter`).
    """
    if initial_poses is None:
        extra = {"final_dr": int(final_dr)} if final_dr else {}
        search = build_search(method, evaluator, budget=budget, seed=seed, batch_size=batch_size, robust_k=robust_k,
                              initial_genomes=initial_genomes, **extra)
        if offspring_filter is not None:
            search.scheduler = offspring_filter(search.scheduler)
        return search.run(progress)
    search = build_search(
        method,
        evaluator,
        budget=max(1, int(budget)),
        seed=seed,
        batch_size=batch_size,
        robust_k=robust_k,
        initial_poses=initial_poses,
        stop_after_initial=continue_budget <= 0,
        **({"final_dr": int(final_dr)} if final_dr else {}),
    )
    if continue_budget > 0:
        rep = search.step()  # generation 0: the transferred poses, whatever they cost
        if progress is not None and rep is not None:
            progress(rep)
        search.settings.budget = search.spent + int(continue_budget)
    return search.run(progress)
