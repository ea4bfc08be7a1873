"""The learned bootstrap (docs/learning.md, "Learned bootstrap"): a grasp model scores many cheap
candidates of the method's own genome space, with no simulation, and the best-scoring ones, at most
one per archive voxel, become the search's initial population; the search then runs as usual, and
every candidate it simulates counts against the budget.
"""

from __future__ import annotations

import time

import numpy as np

from qdgset.errors import ConfigError
from qdgset.learn.model import GraspModel
from qdgset.search.archive import GridArchive
from qdgset.search.methods import get_method
from qdgset.search.spaces import make_space
from qdgset.sim.engine import TrialEngine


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
