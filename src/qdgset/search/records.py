"""What a search is set up with and records: the loop settings, trial counters, per-generation reports, the log of every simulated sample,
and the :class:`SearchResult` a finished search returns (see :mod:`qdgset.search.loop` for how the
counters are spent)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from qdgset.errors import ConfigError
from qdgset.search.archive import GridArchive

DR_POLICIES = ("success", "fit2", "lazy")


@dataclass
class LoopSettings:
    """Settings of the loop shared by every method (see the module docstring)."""

    budget: int = 20_000
    batch_size: int = 500
    init_size: int = 500
    robust_k: int = 3
    dr_policy: str = "success"
    final_dr: int = 0
    skip_robust_cells: bool = False
    dr_early_exit: bool = False
    insert_chunk: int = 0
    stall_generations: int = 200
    eval_chunk: int = 100

    def __post_init__(self) -> None:
        if self.dr_policy not in DR_POLICIES:
            raise ConfigError(f"unknown dr_policy {self.dr_policy!r}; known: {', '.join(DR_POLICIES)}")
        if self.budget < 1:
            raise ConfigError(f"budget must be ≥ 1 simulated trial, got {self.budget}")
        if self.batch_size < 1 or self.init_size < 0:
            raise ConfigError("batch_size must be ≥ 1 and init_size ≥ 0")
        if self.robust_k < 0 or self.final_dr < 0:
            raise ConfigError("robust_k and final_dr must be ≥ 0")
        if self.final_dr and self.final_dr < self.robust_k:
            raise ConfigError(f"final_dr ({self.final_dr}) must be 0 or ≥ robust_k ({self.robust_k})")


#: The label columns of every simulated sample (those of a grasp file's qdgset qualities).
LABELS = ("valid", "touched", "success", "fitness", "robust", "quality", "dr_holds", "dr_trials", "hold_estimate", "hold_lower")

#: The float-valued ones (NaN = not measured).
FLOAT_LABELS = ("quality", "hold_estimate", "hold_lower")


@dataclass
class Counters:
    evaluations_total: int = 0
    evaluations_valid_first: int = 0
    nominal_trials: int = 0
    dr_retrials: int = 0
    final_dr_retrials: int = 0
    dropped_no_pose: int = 0
    dropped_outside: int = 0
    dropped_robust_cell: int = 0
    collision_queries: int = 0
    generations: int = 0
    #: trials whose simulation went unstable (MuJoCo reset it; counted as failed where it happened)
    unstable_rollouts: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class GenerationReport:
    generation: int
    evaluated: int
    evaluations_total: int
    evaluations_valid_first: int
    filled: int
    successful: int
    robust: int
    qd_score: float
    elapsed_s: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class SearchLog:
    """Every simulated sample in evaluation order: pose, genome (NaN if none), labels, trials spent,
    generation and emitter index."""

    poses: list = field(default_factory=list)
    genomes: list = field(default_factory=list)
    labels: dict = field(default_factory=lambda: {k: [] for k in LABELS})
    trials: list = field(default_factory=list)
    generation: list = field(default_factory=list)
    emitter: list = field(default_factory=list)
    size: int = 0

    def append(self, poses, genomes, labels, trials, generation, emitter) -> np.ndarray:
        n = len(poses)
        ids = np.arange(self.size, self.size + n)
        self.poses.append(poses)
        self.genomes.append(genomes)
        for k in LABELS:
            self.labels[k].append(labels[k])
        self.trials.append(trials)
        self.generation.append(np.full(n, generation, np.int32))
        self.emitter.append(emitter)
        self.size += n
        return ids

    def freeze(self, genome_dim: int) -> dict:
        def cat(parts, shape, dtype):
            return np.concatenate(parts) if parts else np.zeros(shape, dtype)

        out = {
            "poses": cat(self.poses, (0, 4, 4), float),
            "genomes": cat(self.genomes, (0, genome_dim), float),
            "trials": cat(self.trials, (0,), np.int64),
            "generation": cat(self.generation, (0,), np.int32),
            "emitter": cat(self.emitter, (0,), np.int64),
        }
        out["labels"] = {k: cat(v, (0,), float if k in FLOAT_LABELS else np.int64) for k, v in self.labels.items()}
        return out


@dataclass
class SearchResult:
    """What a search produced: the archive, every simulated sample, counters and the history."""

    method: str
    seed: int
    archive: GridArchive
    samples: dict
    counters: Counters
    history: list[GenerationReport]
    elapsed_s: float
    settings: LoopSettings
    protocol_id: str
    protocol_json: str
    space: str | None
    emitter_names: list[str]
    emitter_pulls: list[int]
    robust_label: str = ""  # the robust label's rule as JSON (qdgset.sim.label.RobustRule)

    def elite_rows(self) -> np.ndarray:
        """Rows of ``samples`` that are elites of the success archive (ascending cell order)."""
        cells = self.archive.elites(success_only=True)
        return self.archive.sample[cells]

    def output_rows(self, keep: str = "archive+negatives") -> np.ndarray:
        """Rows for a grasp file: ``archive`` (success archive), ``archive+negatives`` (plus every
        simulated non-success, valid or not: ACRONYM-style labelled negatives) or ``all``."""
        n = len(self.samples["trials"])
        if keep == "all":
            return np.arange(n)
        elites = np.sort(self.elite_rows())
        if keep == "archive":
            return elites
        if keep == "archive+negatives":
            neg = np.flatnonzero(self.samples["labels"]["success"] == 0)
            return np.union1d(elites, neg)
        raise ConfigError(f"unknown keep {keep!r}; known: archive, archive+negatives, all")

    def summary(self) -> dict:
        st = self.archive.stats()
        c = self.counters
        return {
            "method": self.method,
            "seed": self.seed,
            **c.as_dict(),
            "filled": st.filled,
            "successful": st.successful,
            "robust": st.robust,
            "qd_score": st.qd_score,
            "mean_quality": st.mean_quality,
            "evals_per_robust": c.evaluations_total / st.robust if st.robust else float("inf"),
            "elapsed_s": self.elapsed_s,
        }
