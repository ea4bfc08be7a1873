"""The learned bootstrap (docs/learning.md, "Learned bootstrap"): a grasp model scores many cheap
candidates of the method's own genome space, with no simulation, and the best-scoring ones, at most
one per archive voxel, become the search's initial population; the search then runs as usual, and
every candidate it simulates counts against the budget.

:class:`PriorFilter` is the other use the learning issue asks to measure: it wraps a search's
scheduler, asks its emitters for ``factor`` times the offspring, and passes on the best-scoring
``n`` of them (the others are never simulated and cost no trial). ``qdgset bench learn --arms``
measured it against the plain prior (docs/learning.md): it helped, so ``search --prior`` and a
``generate`` config with a prior use it by default (factor :data:`PRIOR_FILTER_FACTOR`).
"""

from __future__ import annotations

import time

import numpy as np

from qdgset.errors import ConfigError
from qdgset.learn.model import GraspModel
from qdgset.search.archive import GridArchive
from qdgset.search.emitters import Proposal, Scheduler
from qdgset.search.methods import get_method
from qdgset.search.spaces import make_space
from qdgset.sim.engine import TrialEngine

#: Offspring the filter asks for per one simulated (``search --prior-filter``, ``prior_filter`` in a
#: ``generate`` config); 0 = no filter. Measured by ``qdgset bench learn`` (docs/learning.md).
PRIOR_FILTER_FACTOR = 4


def prior_population(model: GraspModel, evaluator: TrialEngine, method: str, *, candidates: int = 20_000,
                     size: int = 500, seed: int = 0) -> tuple[np.ndarray, dict]:
    """(genomes (k,G), info) of the ``size`` best-scoring of ``candidates`` random genomes of
    ``method``'s space, one per 1 cm wrist voxel; ``info`` says how many were scored and the CPU
    seconds scoring took. ConfigError for a method without a genome space or a model of another
    gripper or protocol."""
    spec = get_method(method)
    if not spec.space:
        raise ConfigError(f"method {spec.name} has no genome space: a prior seeds genome-space methods only")
    model.check(evaluator.gripper, evaluator.protocol.id)
    t0 = time.process_time()
    space = make_space(spec.space, evaluator.obj, gripper=evaluator.gripper)
    rng = np.random.default_rng([int(seed), 0x9121])
    genomes = space.random(int(candidates), rng)
    poses, ok = space.to_poses(genomes)
    genomes, poses = genomes[ok], poses[ok]
    p = model.score(evaluator.obj.mesh, poses, evaluator.gripper) if len(poses) else np.zeros(0)
    archive = GridArchive.for_object(evaluator.obj, 0, reach=evaluator.gripper.fingertip_z)
    cells = archive.index_of(poses[:, :3, 3]) if len(poses) else np.zeros(0, np.int64)
    order = np.lexsort((np.arange(len(p)), -p))  # best first, ties by draw order
    keep = order[cells[order] >= 0]
    _, first = np.unique(cells[keep], return_index=True)
    best = keep[np.sort(first)]  # one per voxel, still best first
    chosen = best[: int(size)]
    info = {"candidates": int(candidates), "decoded": int(len(poses)), "chosen": int(len(chosen)),
            "mean_score_chosen": float(p[chosen].mean()) if len(chosen) else None,
            "mean_score_all": float(p.mean()) if len(p) else None, "cpu_s": time.process_time() - t0}
    return genomes[chosen], info


class PriorFilter:
    """A scheduler whose offspring a model screens: ``factor`` x ``n`` are asked of ``inner``'s
    emitters and the ``n`` with the highest P(robust) (poses that exist first, ties by order) are
    returned; ``tell`` reaches the emitters for those only. ``cpu_s``: the scoring's CPU seconds."""

    def __init__(self, inner: Scheduler, model: GraspModel, evaluator: TrialEngine, factor: int = 4) -> None:
        if factor < 1:
            raise ConfigError(f"the prior filter's factor must be at least 1, got {factor}")
        model.check(evaluator.gripper, evaluator.protocol.id)
        self.inner = inner
        self.model = model
        self.evaluator = evaluator
        self.factor = int(factor)
        self.cpu_s = 0.0
        self.scored = 0

    def __getattr__(self, name: str):  # emitters, pulls, archive, batch_size: the inner scheduler's
        return getattr(self.inner, name)

    def ask(self, rng: np.random.Generator, n: int | None = None) -> Proposal:
        n = self.inner.batch_size if n is None else int(n)
        prop = self.inner.ask(rng, n * self.factor)
        t0 = time.process_time()
        p = np.full(len(prop), -1.0)
        if prop.ok.any():
            p[prop.ok] = self.model.score(self.evaluator.obj.mesh, prop.poses[prop.ok], self.evaluator.gripper)
        keep = np.sort(np.lexsort((np.arange(len(p)), -p))[:n])
        self.cpu_s += time.process_time() - t0
        self.scored += int(prop.ok.sum())
        return prop.select(keep)

    def tell(self, proposal: Proposal, result, trials: np.ndarray) -> None:
        self.inner.tell(proposal, result, trials)
