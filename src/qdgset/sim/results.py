"""What a batch of trials returns: one row of labels per pose, and the costs (any engine).

:class:`TrialResults` holds the label columns of a grasp file (docs/file-format.md) plus cost
counters; :func:`combine_results` builds them from the nominal trials and the re-trials of the
successes, so both engines define ``quality`` and ``robust`` in exactly one place
(docs/protocols.md).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from qdgset.sim.label import RobustRule


@dataclass
class TrialResults:
    """Outcome arrays, one row per pose (the label columns of docs/file-format.md) and cost counters."""

    valid: np.ndarray
    touched: np.ndarray
    success: np.ndarray
    fitness: np.ndarray
    robust: np.ndarray
    quality: np.ndarray  # DR success fraction, NaN where not measured
    dr_holds: np.ndarray
    dr_trials: np.ndarray
    steps: np.ndarray  # simulated timesteps spent on each pose (re-trials included)
    trials: np.ndarray  # simulated trials counted for the budget: 1 + re-trials
    timings: dict = field(default_factory=dict)
    hold_estimate: np.ndarray | None = None  # posterior mean of the hold probability (qdgset.sim.label); NaN: not measured
    hold_lower: np.ndarray | None = None  # its lower confidence bound; NaN where not measured

    def __post_init__(self) -> None:
        for name in ("hold_estimate", "hold_lower"):  # results built without them: not measured
            if getattr(self, name) is None:
                setattr(self, name, np.full(len(self.valid), np.nan))

    def __len__(self) -> int:
        return len(self.valid)

    def labels(self) -> dict[str, np.ndarray]:
        """The label columns of the grasp file (``grasps/qualities/qdgset/*``)."""
        return {
            "valid": self.valid.astype(np.int8),
            "touched": self.touched.astype(np.int8),
            "success": self.success.astype(np.int8),
            "fitness": self.fitness.astype(np.int8),
            "robust": self.robust.astype(np.int8),
            "quality": self.quality.astype(np.float64),
            "dr_holds": self.dr_holds.astype(np.int16),
            "dr_trials": self.dr_trials.astype(np.int16),
            "hold_estimate": self.hold_estimate.astype(np.float64),
            "hold_lower": self.hold_lower.astype(np.float64),
        }

    @staticmethod
    def concatenate(parts: list["TrialResults"]) -> "TrialResults":
        names = ["valid", "touched", "success", "fitness", "robust", "quality", "dr_holds", "dr_trials", "hold_estimate",
                 "hold_lower", "steps", "trials"]
        out = {n: np.concatenate([getattr(p, n) for p in parts]) for n in names}
        timings: dict = {}
        for p in parts:
            for k, v in p.timings.items():
                timings[k] = timings.get(k, 0.0) + v
        return TrialResults(**out, timings=timings)


def blank_outcomes(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(touched, success, fitness, steps) for ``n`` poses before any stepping: nothing touched,
    nothing held, no steps (what a pose keeps when it is never simulated)."""
    return np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, np.int8), np.zeros(n, np.int64)


def with_retrials(
    domain_randomised,
    poses: np.ndarray,
    valid: np.ndarray,
    touched: np.ndarray,
    success: np.ndarray,
    fitness: np.ndarray,
    steps: np.ndarray,
    *,
    seed: int,
    ndr: int,
    rule: RobustRule,
    timings: dict,
) -> TrialResults:
    """The end of every engine's ``evaluate``: ``ndr`` re-trials of each success through the
    engine's ``domain_randomised(poses, seed, ndr) -> (holds, steps)`` (timed as ``"dr"``), then
    :func:`combine_results`."""
    sidx = np.flatnonzero(success)
    holds = dr_steps = None
    if ndr > 0 and len(sidx):
        t0 = time.perf_counter()
        holds, dr_steps = domain_randomised(poses[sidx], seed, ndr)
        timings["dr"] = time.perf_counter() - t0
    return combine_results(valid, touched, success, fitness, steps, holds, dr_steps, rule, timings)


def combine_results(
    valid: np.ndarray,
    touched: np.ndarray,
    success: np.ndarray,
    fitness: np.ndarray,
    steps: np.ndarray,
    holds: np.ndarray | None,
    dr_steps: np.ndarray | None,
    rule: RobustRule,
    timings: dict,
) -> TrialResults:
    """Labels of a batch from its nominal trials and the re-trials of its successes (any engine).

    ``holds`` is (n_success, ndr): whether each re-trial of each success (in index order) survived
    both shakes, or None when no re-trials ran; ``dr_steps`` the steps they cost per success.
    ``robust`` = both shakes survived and ``rule`` (a :class:`~qdgset.sim.label.RobustRule`)
    decides robust on the re-trials in index order; quality, the hold estimate and its lower bound
    use every re-trial run.
    """
    n = len(valid)
    quality = np.full(n, np.nan)
    dr_holds = np.zeros(n, np.int16)
    dr_count = np.zeros(n, np.int16)
    robust_dr = np.ones(n, bool)
    steps = steps.copy()
    if holds is not None:
        sidx = np.flatnonzero(success)
        ndr = holds.shape[1]
        dr_holds[sidx] = holds.sum(axis=1)
        dr_count[sidx] = ndr
        quality[sidx] = holds.mean(axis=1)
        robust_dr[sidx] = rule.decide(holds)[0]
        steps[sidx] += dr_steps
    return TrialResults(
        valid=valid,
        touched=touched,
        success=success,
        fitness=fitness,
        robust=(fitness == 2) & robust_dr,
        quality=quality,
        dr_holds=dr_holds,
        dr_trials=dr_count,
        hold_estimate=rule.estimate(dr_holds, dr_count),
        hold_lower=rule.lower(dr_holds, dr_count),
        steps=steps,
        trials=np.ones(n, np.int64) + dr_count,
        timings=timings,
    )
