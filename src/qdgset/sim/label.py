"""The robust label: the rule that turns a grasp's randomised re-trials into ``robust`` (docs/protocols.md,
"The robust label").

Two rules, both sequential (re-trials are read in index order, and the rule says after each one
whether the grasp is robust, not robust, or still undecided):

- ``k-of-k`` (the QDGset paper's, protocols @1-@3): robust = the first ``k`` re-trials all held; a
  drop decides "not robust" at once. With fewer than ``k`` re-trials run in all (``--dr 1``), the
  ones run must all hold (as qdgset always did).
- ``bayes`` (from ``qdg-shake@4``): the hold probability ``p`` of a grasp under the protocol's
  randomisation gets a Beta(``prior``) prior; after ``h`` holds in ``n`` re-trials its posterior is
  Beta(a + h, b + n - h). Robust = P(p ≥ ``p0`` | h, n) ≥ ``confidence``, decided at the first
  re-trial where that holds; the test gives up (not robust) once P(p ≥ p0 | h, n) falls below
  ``futility``, or as soon as no run of outcomes left before ``max_trials`` can reach "robust"
  (curtailment: under @4's prior a drop before the 11th re-trial decides at once). Because the
  decision is a posterior probability given the re-trials themselves, choosing among many grasps
  by their re-trials (what a search does) does not bias it as long as the prior describes the
  grasps tried, unlike a fixed k of k that a lucky grasp passes (the winner's curse of QD in noisy
  domains, Flageat & Cully 2024); a search therefore fits its object's own prior (:func:`fit_prior`).

Both rules give every grasp with re-trials a **hold estimate** (the posterior mean of ``p``) and a
**lower bound** (the posterior ``1 - confidence`` quantile); the k-of-k rule uses the Jeffreys
prior Beta(0.5, 0.5) and confidence 0.9 for these.

Every function is vectorised over grasps and depends only on each grasp's own counts (and the
prior), so labels never depend on the batch.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from functools import cached_property

import numpy as np

from qdgset.errors import ConfigError


def _beta():
    """scipy's Beta distribution, imported on first use (``qdgset --help`` reads this module)."""
    from scipy.stats import beta

    return beta


#: The rules by name.
RULES = ("k-of-k", "bayes")
#: Decisions returned by :meth:`RobustRule.status`.
UNDECIDED, ROBUST, NOT_ROBUST = 0, 1, -1


@dataclass(frozen=True)
class RobustRule:
    """How ``robust`` is decided from re-trials (see the module docstring). Probabilities in (0, 1)."""

    kind: str = "k-of-k"
    k: int = 3
    p0: float = 0.8
    confidence: float = 0.9
    prior_a: float = 0.5
    prior_b: float = 0.5
    futility: float = 0.05
    max_trials: int = 20
    version: int = 1
    #: where the prior comes from: "protocol" (its settings) or "object (N grasps)" (fitted to the
    #: re-trials of one object's search, :func:`fit_prior`)
    prior_source: str = "protocol"

    def __post_init__(self) -> None:
        if self.kind not in RULES:
            raise ConfigError(f"unknown robust label rule {self.kind!r}; known: {', '.join(RULES)}")
        for name in ("p0", "confidence"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 < float(v) < 1.0):
                raise ConfigError(f"robust label: {name} must lie strictly between 0 and 1, got {v!r}")
        if not (0.0 <= self.futility < self.confidence):
            raise ConfigError(f"robust label: futility must lie in [0, confidence), got {self.futility!r}")
        if not (self.prior_a > 0 and self.prior_b > 0):
            raise ConfigError(f"robust label: the Beta prior needs positive a and b, got {self.prior_a}, {self.prior_b}")
        if self.kind == "k-of-k" and self.k < 0:
            raise ConfigError(f"robust label: k must be ≥ 0, got {self.k}")
        if self.kind == "bayes":
            if self.max_trials < 1:
                raise ConfigError(f"robust label: max_trials must be ≥ 1, got {self.max_trials}")
            # an object's own prior may put "robust" out of reach within the cap: that is a finding
            if self.prior_source == "protocol" and self.min_trials > self.max_trials:
                raise ConfigError(f"robust label: {self.min_trials} straight holds are needed for confidence "
                                  f"{self.confidence} at p0 = {self.p0}, more than max_trials = {self.max_trials}")

    # ------------------------------------------------------------------ identity
    @property
    def id(self) -> str:
        """``kind@version`` with its settings, the value written to ``run/robust_label``."""
        if self.kind == "k-of-k":
            return f"k-of-k@{self.version}(k={self.k})"
        return (f"bayes@{self.version}(p0={self.p0:g},confidence={self.confidence:g},prior=Beta({self.prior_a:.3g},"
                f"{self.prior_b:.3g}) from {self.prior_source},futility={self.futility:g},max_trials={self.max_trials})")

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "RobustRule":
        """The rule of a record; keys this version does not know are left out (a record is data)."""
        d = json.loads(text)
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})

    def with_prior(self, a: float, b: float, source: str) -> "RobustRule":
        """The same rule under another Beta prior (an object's own, :func:`fit_prior`)."""
        return replace(self, prior_a=float(a), prior_b=float(b), prior_source=str(source))

    def posterior(self, holds: np.ndarray, trials: np.ndarray) -> np.ndarray:
        """P(hold probability ≥ p0 | holds of trials) (the prior's where none ran)."""
        h = np.asarray(holds, float)
        n = np.asarray(trials, float)
        return _beta().sf(self.p0, self.prior_a + h, self.prior_b + np.maximum(n - h, 0))

    @property
    def trials_cap(self) -> int:
        """Re-trials the decision may take at most (k for k-of-k)."""
        return int(self.k) if self.kind == "k-of-k" else int(self.max_trials)

    @cached_property
    def min_trials(self) -> int:
        """Straight holds needed for a robust decision (a large number where no run of holds within
        1,000 re-trials reaches the confidence: an object's prior may make "robust" unreachable)."""
        if self.kind == "k-of-k":
            return int(self.k)
        n = np.arange(1001)
        ok = _beta().sf(self.p0, self.prior_a + n, self.prior_b) >= self.confidence
        return int(np.argmax(ok)) if ok.any() else 10**6

    # ------------------------------------------------------------------ decisions
    @cached_property
    def _table(self) -> np.ndarray:
        """(cap+1, cap+1) int8: status after h holds (column) in n re-trials (row)."""
        cap = self.trials_cap
        t = np.zeros((cap + 1, cap + 1), np.int8)
        for n in range(cap + 1):
            h = np.arange(n + 1)
            if self.kind == "k-of-k":
                s = np.where(h < n, NOT_ROBUST, np.where(n >= self.k, ROBUST, UNDECIDED))
            else:
                post = self.posterior(h, np.full(len(h), n))
                s = np.where(post >= self.confidence, ROBUST, np.where(post < self.futility, NOT_ROBUST, UNDECIDED))
                if n == cap:
                    s = np.where(s == UNDECIDED, NOT_ROBUST, s)
            t[n, : n + 1] = s
        if self.kind == "bayes":
            # curtailment: where no run of outcomes left before the cap can reach ROBUST, the test is
            # decided already (NOT_ROBUST); the labels are those of the full test, in fewer re-trials
            can = t[cap] == ROBUST
            for n in range(cap - 1, -1, -1):
                h = np.arange(n + 1)
                reach = (t[n, : n + 1] == ROBUST) | ((t[n, : n + 1] == UNDECIDED) & (can[h] | can[h + 1]))
                t[n, : n + 1] = np.where((t[n, : n + 1] == UNDECIDED) & ~reach, NOT_ROBUST, t[n, : n + 1])
                can = np.zeros(cap + 1, bool)
                can[: n + 1] = reach
        return t

    def status(self, holds: np.ndarray, trials: np.ndarray) -> np.ndarray:
        """(n,) int8 decision after ``holds`` of ``trials`` re-trials: ROBUST, NOT_ROBUST or UNDECIDED."""
        h = np.asarray(holds, np.int64).reshape(-1)
        n = np.asarray(trials, np.int64).reshape(-1)
        cap = self.trials_cap
        out = np.zeros(len(n), np.int8)
        inside = n <= cap
        out[inside] = self._table[n[inside], h[inside]]
        # past the cap (more re-trials ran, e.g. a final quality pass): the posterior on all of them
        past = ~inside
        if past.any():
            if self.kind == "k-of-k":
                out[past] = np.where(h[past] == n[past], ROBUST, NOT_ROBUST)
            else:
                out[past] = np.where(self.posterior(h[past], n[past]) >= self.confidence, ROBUST, NOT_ROBUST)
        return out

    def decide(self, holds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Robust (n,) bool and the re-trials the decision took (n,) from ``holds`` (n, m), re-trials in
        index order. Where the test is still undecided after the m given (m below the cap), the grasp
        is not robust, except under k-of-k with m < k, where all m must hold (qdgset's ``--dr`` < k)."""
        H = np.asarray(holds, bool)
        n, m = H.shape
        if n == 0:
            return np.zeros(0, bool), np.zeros(0, np.int64)
        if self.kind == "k-of-k" and m <= self.k:
            robust = H.all(axis=1)
            first_drop = np.where(H.all(axis=1), m, np.argmin(H, axis=1) + 1)
            return robust, first_drop
        cum = np.cumsum(H, axis=1)
        mm = min(m, self.trials_cap)
        st = np.stack([self.status(cum[:, j], np.full(n, j + 1)) for j in range(mm)], axis=1)
        decided = st != UNDECIDED
        any_dec = decided.any(axis=1)
        first = np.where(any_dec, np.argmax(decided, axis=1), mm - 1)
        robust = any_dec & (st[np.arange(n), first] == ROBUST)
        return robust, first + 1

    # ------------------------------------------------------------------ estimates
    def estimate(self, holds: np.ndarray, trials: np.ndarray) -> np.ndarray:
        """Posterior mean of the hold probability (NaN where no re-trial ran)."""
        h = np.asarray(holds, float)
        n = np.asarray(trials, float)
        a, b = self.prior_a, self.prior_b
        return np.where(n > 0, (a + h) / (a + b + np.maximum(n, 0)), np.nan)

    def lower(self, holds: np.ndarray, trials: np.ndarray) -> np.ndarray:
        """Posterior ``1 - confidence`` quantile of the hold probability (NaN where none ran)."""
        h = np.asarray(holds, float)
        n = np.asarray(trials, float)
        a, b = self.prior_a, self.prior_b
        q = _beta().ppf(1.0 - self.confidence, a + h, b + np.maximum(n - h, 0))
        return np.where(n > 0, q, np.nan)


#: The largest strength a + b an object's prior may take (near-identical grasps); the smallest is the
#: protocol prior's (an object's prior is never vaguer than the protocol's).
MAX_STRENGTH = 30.0


def fit_prior(holds: np.ndarray, trials: np.ndarray, fallback: tuple[float, float], *, min_grasps: int = 30
              ) -> tuple[float, float, int]:
    """An object's own Beta(a, b) prior of hold probabilities from many grasps' re-trials (empirical
    Bayes): the beta-binomial maximum-likelihood mean a / (a + b) and strength a + b, the strength
    held between that of ``fallback`` (the protocol's prior) and :data:`MAX_STRENGTH`. ``holds`` /
    ``trials`` per grasp; grasps without re-trials are left out. The likelihood of a sequence of
    re-trials does not depend on the rule that decided when to stop them (it is ∏ p^h (1-p)^(n-h)
    whatever the stopping rule), so grasps stopped at their first drop and grasps run to a decision
    enter alike.

    The bounds matter: a search stops most tests at their first re-trial, which says little of how
    spread the grasps are, and an unbounded fit collapsed to a point on the YCB tennis ball
    (Beta(1090, 418)); at strength 30 a prior still lets a grasp with a long run of holds show it.

    With fewer than ``min_grasps`` grasps, ``fallback`` is returned. Returns (a, b, grasps used).
    Deterministic (a fixed start and a bounded gradient method)."""
    from scipy.optimize import minimize
    from scipy.special import betaln

    h = np.asarray(holds, float).reshape(-1)
    n = np.asarray(trials, float).reshape(-1)
    keep = n > 0
    h, n = h[keep], n[keep]
    if len(h) < min_grasps:
        return float(fallback[0]), float(fallback[1]), int(len(h))
    k0 = float(fallback[0]) + float(fallback[1])
    m0 = float(fallback[0]) / k0

    def nll(x: np.ndarray) -> float:
        m, k = x
        a, b = m * k, (1.0 - m) * k
        return float(-(betaln(a + h, b + n - h) - betaln(a, b)).sum())

    res = minimize(nll, np.array([m0, k0]), method="L-BFGS-B", bounds=[(0.005, 0.995), (k0, max(k0, MAX_STRENGTH))])
    m, k = (float(v) for v in res.x) if np.all(np.isfinite(res.x)) else (m0, k0)
    return m * k, (1.0 - m) * k, int(len(h))


def stored_estimate(labels: Mapping[str, np.ndarray], rule: RobustRule) -> np.ndarray:
    """A grasp file's hold estimates: its ``hold_estimate`` column, or for files written before it
    (k of k, record version < 3) the rule's posterior mean of their ``dr_holds``/``dr_trials``
    (NaN where no re-trial ran, or where the file has no counts)."""
    if "hold_estimate" in labels:
        return np.asarray(labels["hold_estimate"], float)
    n = len(labels["robust"])
    if "dr_trials" not in labels:
        return np.full(n, np.nan)
    return np.asarray(rule.estimate(labels["dr_holds"], labels["dr_trials"]), float)


def rule_from_record(robust_label: str | None, robust_k: int | None) -> RobustRule:
    """The rule of a stored result: its ``robust_label`` JSON, or k-of-k with the record's ``robust_k``
    (every file written before labels were versioned)."""
    if robust_label:
        try:
            return RobustRule.from_json(robust_label)
        except (ValueError, TypeError) as e:
            raise ConfigError(f"unreadable robust label record {robust_label[:80]!r}: {e}") from e
    return RobustRule(kind="k-of-k", k=int(robust_k or 3))
