"""Named search methods: a genome space or baseline sampler, emitters, and loop settings.

Names (``qdgset search --method NAME``):

- ``SPACE-me-scs`` / ``SPACE-me-rand`` (SPACE = contact, approach, antipodal, raw): QDG-6DoF's
  MAP-Elites with success-based parent selection (after 500 successful cells) or uniform parents;
  σ = 0.05 on every gene; 500 offspring per generation; re-trials for every success
  (``dr_policy="success"``). ``contact-me-scs`` is the paper's reference configuration.
- ``SPACE-random``: uniform random genomes of the space, no selection.
- ``uniform``, ``surface-normal``, ``approach``, ``antipodal``, ``polar``: the samplers of "A
  Billion Ways to Grasp" (``approach``: surface point, inward normal tilted up to 45°, any roll,
  palm 0–4.6 cm from the surface), with the default method's lean trial accounting (:data:`LEAN`),
  so that the bench compares the default with each sampler at its strongest.
- ``SPACE-robust``, ``approach-robust`` being :data:`DEFAULT_METHOD`: MAP-Elites whose parents are
  drawn among the robust cells once 10 exist (else the successful, else all occupied cells),
  curiosity-weighted, σ = 0.05, with the lean accounting: re-trials only for grasps that survived
  both shakes in a cell that is not robust yet, one candidate per cell at a time and stopped at the
  first drop (the robust labels are those of the full k re-trials), no simulation of wrists in
  robust cells, generations screened and inserted in chunks of 100. Chosen on ``qdgset bench
  search`` (docs/method.md has the figures and why each part is there).
- ``approach-robust-polar``: ``approach-robust`` and the polar sampler as a second emitter (its
  poses given approach-space genomes through :meth:`GenomeSpace.from_poses`, so its finds can be
  parents), a UCB bandit sharing each generation. On the whole bench at 8,000 trials (seed 0):
  1.45× ``approach-robust`` on the YCB Rubik's cube, 1.3× on the cracker box, 0.84–0.88× on the
  bottle, knife and scissors, 2× the best sampler on the same objects; not the default
  (docs/method.md).
- ``contact-lazy``: ``contact-me-scs`` that spends no simulation where it cannot change the archive:
  re-trials only for grasps that survived both shakes and whose voxel is not robust yet
  (``dr_policy="lazy"``), and no trial at all for proposals whose wrist voxel already holds a
  robust elite (``skip_robust_cells``; such an elite has the top rank, nothing can replace it).
- ``SPACE-curious``: ``contact-lazy`` (in that space) with curiosity-weighted parent selection
  (Cully & Demiris 2018): a parent's weight grows with the offspring that made a voxel newly
  successful or newly robust and shrinks with those that did not (or were screened out). The
  default before ``approach-robust``; kept for comparison.
- ``contact-bandit``: ``contact-lazy`` with a UCB1 bandit sharing each generation among four
  emitters (curiosity σ = 0.02 / 0.05 / 0.15, scs σ = 0.05); measured no better than
  ``contact-curious`` on the YCB mug, kept for experiments.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from qdgset.errors import ConfigError
from qdgset.search.archive import GridArchive
from qdgset.search.baselines import SAMPLERS, make_sampler
from qdgset.search.emitters import GaussianEmitter, ParentSelector, RandomEmitter, SamplerEmitter, Scheduler
from qdgset.search.loop import LoopSettings, Search
from qdgset.search.spaces import SPACES, make_space
from qdgset.sim.protocol import DEFAULT_PROTOCOL
from qdgset.sim.trial import Evaluator


@dataclass(frozen=True)
class MethodSpec:
    """How a method is built.

    ``kind``: ``qd`` (Gaussian emitters over ``space``), ``random`` (random genomes of ``space``) or
    ``sampler`` (the baseline ``sampler``). For ``qd``: one emitter per ``(selection, sigma)`` in
    ``emitters``, shared through a UCB bandit when ``bandit`` (else round-robin), plus the baseline
    ``mix_sampler`` as one more emitter whose samples get genomes of ``space`` (so they can be
    parents).
    """

    name: str
    kind: str
    space: str | None = None
    sampler: str | None = None
    emitters: tuple[tuple[str, float], ...] = (("scs", 0.05),)
    bandit: bool = False
    scs_threshold: int = 500
    dr_policy: str = "success"
    skip_robust_cells: bool = False
    dr_early_exit: bool = False
    insert_chunk: int = 0
    mix_sampler: str | None = None
    description: str = ""
    extra: dict = field(default_factory=dict)


#: The trial accounting of the default method, given to the baseline samplers too so that they are
#: compared at their strongest: re-trials only for grasps that survived both shakes in a cell that is
#: not robust yet, one candidate per cell at a time, stopped at the first drop; no simulation of
#: wrists in robust cells; generations screened and inserted in chunks of 100.
LEAN = {"dr_policy": "lazy", "skip_robust_cells": True, "dr_early_exit": True, "insert_chunk": 100}


def _registry() -> dict[str, MethodSpec]:
    reg: dict[str, MethodSpec] = {}
    for sp in SPACES:
        reg[f"{sp}-me-scs"] = MethodSpec(f"{sp}-me-scs", "qd", space=sp, emitters=(("scs", 0.05),), description=f"ME-scs in the {sp} space (QDG-6DoF)")
        reg[f"{sp}-me-rand"] = MethodSpec(f"{sp}-me-rand", "qd", space=sp, emitters=(("uniform", 0.05),), description=f"ME-rand in the {sp} space")
        reg[f"{sp}-random"] = MethodSpec(f"{sp}-random", "random", space=sp, description=f"uniform random genomes of the {sp} space")
    for sa in SAMPLERS:
        reg[sa] = MethodSpec(sa, "sampler", sampler=sa, **LEAN, description=f"{sa} sampler (Eppner et al. 2019), with the default method's trial accounting")
    reg["contact-lazy"] = MethodSpec(
        "contact-lazy", "qd", space="contact", dr_policy="lazy", skip_robust_cells=True,
        description="contact-me-scs with re-trials only where they can change the archive and no simulation of wrists in already-robust cells",
    )
    for sp in SPACES:
        reg[f"{sp}-curious"] = MethodSpec(
            f"{sp}-curious", "qd", space=sp, emitters=(("curiosity", 0.05),), dr_policy="lazy", skip_robust_cells=True,
            description=f"{sp}-me-scs with lazy re-trials, no simulation in robust voxels, curiosity-weighted parents",
        )
    for sp in SPACES:
        reg[f"{sp}-robust"] = MethodSpec(
            f"{sp}-robust", "qd", space=sp, emitters=(("robust", 0.05),), **LEAN,
            description=f"MAP-Elites in the {sp} space, curiosity-weighted parents among robust cells, lean trial accounting",
        )
    reg["approach-robust-polar"] = MethodSpec(
        "approach-robust-polar", "qd", space="approach", emitters=(("robust", 0.05),), bandit=True, mix_sampler="polar", **LEAN,
        description="approach-robust and the polar sampler (its finds given approach-space genomes) shared by a UCB bandit",
    )
    reg["contact-bandit"] = MethodSpec(
        "contact-bandit", "qd", space="contact",
        emitters=(("curiosity", 0.02), ("curiosity", 0.05), ("curiosity", 0.15), ("scs", 0.05)),
        bandit=True, dr_policy="lazy", skip_robust_cells=True,
        description="contact-lazy with a UCB bandit over curiosity/scs emitters of several mutation sizes",
    )
    return reg


METHODS: dict[str, MethodSpec] = _registry()
#: The method ``qdgset search`` uses when none is named (chosen on ``qdgset bench search``).
DEFAULT_METHOD = "approach-robust"
#: The paper's reference QD method.
REFERENCE_METHOD = "contact-me-scs"


def get_method(name: str) -> MethodSpec:
    if name == "default":
        name = DEFAULT_METHOD
    if name not in METHODS:
        raise ConfigError(f"unknown search method {name!r}; known: {', '.join(METHODS)} (or 'default')")
    return METHODS[name]


def build_search(
    method: str | MethodSpec,
    evaluator,
    *,
    budget: int = 20_000,
    seed: int = 0,
    robust_k: int | None = None,
    final_dr: int = 0,
    batch_size: int = 500,
    init_size: int | None = None,
    initial_genomes: np.ndarray | None = None,
    initial_poses: np.ndarray | None = None,
    stop_after_initial: bool = False,
    initial_stop=None,
    cell_size: float = 0.01,
    margin: float = 0.02,
    **overrides,
) -> Search:
    """A ready-to-run :class:`Search` of ``method`` on ``evaluator``'s object.

    ``robust_k`` defaults to the evaluator's. ``overrides`` replace :class:`MethodSpec` fields
    (e.g. ``dr_policy="fit2"``, ``scs_threshold=100``) for experiments. ``initial_stop``: see
    :class:`~qdgset.search.loop.Search` (a seeded generation 0 that may stop early).
    """
    spec = get_method(method) if isinstance(method, str) else method
    if overrides:
        spec = replace(spec, **overrides)
    obj = evaluator.obj
    k = evaluator.robust_k if robust_k is None else int(robust_k)
    if k != evaluator.robust_k:
        evaluator.robust_k = k
    settings = LoopSettings(
        budget=int(budget),
        batch_size=int(batch_size),
        init_size=int(batch_size if init_size is None else init_size),
        robust_k=k,
        dr_policy=spec.dr_policy,
        final_dr=int(final_dr),
        skip_robust_cells=spec.skip_robust_cells,
        dr_early_exit=spec.dr_early_exit,
        insert_chunk=spec.insert_chunk,
    )
    gripper = evaluator.gripper
    space = make_space(spec.space, obj, gripper=gripper, engine=evaluator) if spec.space else None
    # under a sequential robust label elites are compared by their hold estimate (archive.py)
    rank = "quality" if evaluator.label_rule.kind == "k-of-k" else "estimate"
    archive = GridArchive.for_object(obj, space.dim if space else 0, cell_size=cell_size, margin=margin,
                                     reach=gripper.fingertip_z, rank=rank)
    if spec.kind == "qd":
        emitters = [
            GaussianEmitter(space, ParentSelector(sel, threshold=spec.scs_threshold), np.asarray(sigma, float),
                            name=f"{sel}-{float(np.mean(sigma)):g}")
            for sel, sigma in spec.emitters
        ]
        if spec.mix_sampler:
            sampler = make_sampler(spec.mix_sampler, obj, center=archive.center, side=archive.side, gripper=gripper,
                                   engine=evaluator)
            emitters.append(SamplerEmitter(sampler, spec.mix_sampler, space=space))
        initial = Scheduler(archive, [RandomEmitter(space)], batch_size=batch_size)
    elif spec.kind == "random":
        emitters = [RandomEmitter(space)]
        initial = None
    elif spec.kind == "sampler":
        sampler = make_sampler(spec.sampler, obj, center=archive.center, side=archive.side, gripper=gripper,
                               engine=evaluator)
        emitters = [SamplerEmitter(sampler, spec.sampler)]
        initial = None
    else:
        raise ConfigError(f"method {spec.name}: unknown kind {spec.kind!r}")
    scheduler = Scheduler(archive, emitters, batch_size=batch_size, bandit=spec.bandit)
    if (initial_genomes is not None or initial_poses is not None) and space is None and initial_genomes is not None:
        raise ConfigError(f"method {spec.name} has no genome space: seed it with poses, not genomes")
    return Search(
        evaluator,
        archive,
        scheduler,
        settings,
        seed=seed,
        method=spec.name,
        space=space,
        initial=initial,
        initial_genomes=initial_genomes,
        initial_poses=initial_poses,
        stop_after_initial=stop_after_initial,
        initial_stop=initial_stop,
    )


def run_search(obj_or_evaluator, method: str = DEFAULT_METHOD, *, progress=None, threads: int = 1, protocol: str = DEFAULT_PROTOCOL, **kwargs):
    """Search one object (a PreparedObject or an Evaluator) and return the SearchResult."""

    ev = obj_or_evaluator if isinstance(obj_or_evaluator, Evaluator) else Evaluator(obj_or_evaluator, protocol=protocol, threads=threads)
    return build_search(method, ev, **kwargs).run(progress)
