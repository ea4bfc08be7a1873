"""Emitters (who proposes the next grasps) and the scheduler that shares a generation among them.

pyribs-style split: the archive stores elites, an emitter turns the archive into a batch of
proposals (:meth:`Emitter.ask`) and learns from what happened to them (:meth:`Emitter.tell`), and
the :class:`Scheduler` asks its emitters for one generation and reports the outcome back. Every
random draw comes from the Generator passed in.

Parent selection (:class:`ParentSelector`), over elites that carry a genome:

- ``uniform`` (ME-rand): all occupied cells;
- ``scs`` (ME-scs): the successful cells once at least ``threshold`` exist (the reference waits
  for 500), else all occupied cells;
- ``curiosity``: the ``scs`` pool, each cell weighted by ``exp(curiosity)``, where a cell's
  curiosity (kept by the selector, reset when the cell's elite changes) gains ``+1`` for each offspring that made a cell newly
  successful or newly robust and loses ``penalty`` for each offspring that did neither
  (Cully & Demiris 2018's curiosity score, clipped to [-``clip``, ``clip``]);
- ``robust``: curiosity weights over the robust cells once at least ``robust_threshold`` exist,
  else over the successful cells, else over all occupied cells: parents are the grasps that
  already hold under randomisation, whose neighbours are the likeliest to hold too.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from qdgset.errors import ConfigError
from qdgset.search.archive import AddResult, GridArchive
from qdgset.search.baselines import Sampler
from qdgset.search.spaces import GenomeSpace


@dataclass
class Proposal:
    """A batch of candidate grasps: poses (n,4,4), ``ok`` (pose exists), genomes (n,G) or None,
    parent cells (n,) (-1 for none) and the proposing emitter's index (set by the scheduler)."""

    poses: np.ndarray
    ok: np.ndarray
    genomes: np.ndarray | None = None
    parents: np.ndarray | None = None
    emitter: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.poses)

    def select(self, rows: np.ndarray) -> "Proposal":
        return Proposal(
            poses=self.poses[rows],
            ok=self.ok[rows],
            genomes=None if self.genomes is None else self.genomes[rows],
            parents=None if self.parents is None else self.parents[rows],
            emitter=None if self.emitter is None else self.emitter[rows],
        )

    @staticmethod
    def concatenate(parts: list["Proposal"], genome_dim: int) -> "Proposal":
        def genomes(p: Proposal) -> np.ndarray:
            return p.genomes if p.genomes is not None else np.full((len(p), genome_dim), np.nan)

        def col(p: Proposal, name: str, fill: int) -> np.ndarray:
            v = getattr(p, name)
            return v if v is not None else np.full(len(p), fill, np.int64)

        return Proposal(
            poses=np.concatenate([p.poses for p in parts]) if parts else np.zeros((0, 4, 4)),
            ok=np.concatenate([p.ok for p in parts]) if parts else np.zeros(0, bool),
            genomes=np.concatenate([genomes(p) for p in parts]) if parts else np.zeros((0, genome_dim)),
            parents=np.concatenate([col(p, "parents", -1) for p in parts]) if parts else np.zeros(0, np.int64),
            emitter=np.concatenate([col(p, "emitter", -1) for p in parts]) if parts else np.zeros(0, np.int64),
        )


SELECTIONS = ("uniform", "scs", "curiosity", "robust")


#: Under a sequential robust label, the hold estimate from which a cell's elite is a parent of the
#: ``robust`` selector before it is certified (qdgset.search.archive, rank "estimate").
HOLD_PARENT = 0.75


@dataclass
class ParentSelector:
    """How parents are drawn from the archive (see the module docstring)."""

    kind: str = "scs"
    threshold: int = 500
    penalty: float = 0.5
    clip: float = 6.0
    robust_threshold: int = 10
    _curiosity: np.ndarray | None = field(default=None, repr=False, compare=False)
    _owner: np.ndarray | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.kind not in SELECTIONS:
            raise ConfigError(f"unknown parent selection {self.kind!r}; known: {', '.join(SELECTIONS)}")

    def pool(self, archive: GridArchive) -> np.ndarray:
        has_genome = ~np.isnan(archive.genome[:, 0])
        occupied = np.flatnonzero(archive.occupied & has_genome)
        if self.kind == "uniform":
            return occupied
        if self.kind == "robust":
            good = archive.robust
            if archive.rank == "estimate":
                # a sequential label certifies few grasps and late: cells whose elite's hold estimate
                # reaches HOLD_PARENT are parents too (each estimate is a posterior mean over its own
                # re-trials, never one lucky run)
                good = good | (np.nan_to_num(archive.estimate, nan=0.0) >= HOLD_PARENT)
            rob = np.flatnonzero(good & has_genome)
            if len(rob) >= self.robust_threshold:
                return rob
            succ = np.flatnonzero(archive.success & has_genome)
            return succ if len(succ) else occupied
        succ = np.flatnonzero(archive.success & has_genome)
        return succ if len(succ) >= self.threshold else occupied

    def curiosity(self, archive: GridArchive, cells: np.ndarray) -> np.ndarray:
        """Curiosity of ``cells``' current elites; a cell whose elite changed since (another
        ``archive.sample`` id) starts again from 0."""
        if self._curiosity is None or len(self._curiosity) != archive.cells:
            self._curiosity = np.zeros(archive.cells)
            self._owner = np.full(archive.cells, -2, np.int64)
        cells = np.asarray(cells, np.int64)
        stale = cells[self._owner[cells] != archive.sample[cells]]
        self._curiosity[stale] = 0.0
        self._owner[stale] = archive.sample[stale]
        return self._curiosity[cells]

    def select(self, archive: GridArchive, n: int, rng: np.random.Generator) -> np.ndarray | None:
        pool = self.pool(archive)
        if len(pool) == 0:
            return None
        if self.kind not in ("curiosity", "robust"):
            return pool[rng.integers(len(pool), size=n)]
        w = np.exp(np.clip(self.curiosity(archive, pool), -self.clip, self.clip))
        return pool[rng.choice(len(pool), size=n, p=w / w.sum())]

    def feedback(self, archive: GridArchive, parents: np.ndarray, gained: np.ndarray) -> None:
        if self.kind not in ("curiosity", "robust"):
            return
        ok = parents >= 0
        cells = np.unique(parents[ok])
        self.curiosity(archive, cells)  # reset the cells whose elite changed
        delta = np.where(gained, 1.0, -self.penalty)
        np.add.at(self._curiosity, parents[ok], delta[ok])
        self._curiosity[cells] = np.clip(self._curiosity[cells], -self.clip, self.clip)


class Emitter:
    """Base class: ``ask(archive, n, rng) -> Proposal``; ``tell(archive, proposal, add_result)``."""

    name = "emitter"

    def ask(self, archive: GridArchive, n: int, rng: np.random.Generator) -> Proposal:
        raise NotImplementedError

    def tell(self, archive: GridArchive, proposal: Proposal, result: AddResult) -> None:
        pass


class RandomEmitter(Emitter):
    """Uniform random genomes (the initial population; "random sampling in a genome space")."""

    def __init__(self, space: GenomeSpace) -> None:
        self.space = space
        self.name = f"{space.name}-random"

    def ask(self, archive: GridArchive, n: int, rng: np.random.Generator) -> Proposal:
        g = self.space.random(n, rng)
        poses, ok = self.space.to_poses(g)
        return Proposal(poses=poses, ok=ok, genomes=g)


class GaussianEmitter(Emitter):
    """MAP-Elites variation: a parent from ``selector``, Gaussian noise ``sigma`` on every gene, clipped.

    ``sigma`` may be a scalar or one value per gene. Falls back to random genomes while the
    archive holds no parent.
    """

    def __init__(self, space: GenomeSpace, selector: ParentSelector | None = None, sigma: float | np.ndarray = 0.05, name: str | None = None) -> None:
        self.space = space
        self.selector = selector or ParentSelector()
        self.sigma = np.broadcast_to(np.asarray(sigma, float), (space.dim,)).copy()
        if np.any(self.sigma < 0):
            raise ConfigError("mutation sigma must be ≥ 0")
        self.name = name or f"gauss-{self.selector.kind}-{float(self.sigma.mean()):g}"

    def ask(self, archive: GridArchive, n: int, rng: np.random.Generator) -> Proposal:
        parents = self.selector.select(archive, n, rng)
        if parents is None:
            g = self.space.random(n, rng)
            parents = np.full(n, -1, np.int64)
        else:
            g = np.clip(archive.genome[parents] + rng.normal(size=(n, self.space.dim)) * self.sigma, -1.0, 1.0)
        poses, ok = self.space.to_poses(g)
        return Proposal(poses=poses, ok=ok, genomes=g, parents=parents)

    def tell(self, archive: GridArchive, proposal: Proposal, result: AddResult) -> None:
        if proposal.parents is not None:
            self.selector.feedback(archive, proposal.parents, result.new_success | result.new_robust)


class SamplerEmitter(Emitter):
    """A baseline sampler as an emitter (no parents). With ``space``, each pose gets the space's
    best-effort genome (:meth:`GenomeSpace.from_poses`), so that its finds can be parents of the
    Gaussian emitters it is mixed with; without, its samples carry no genome."""

    def __init__(self, sampler: Sampler, name: str, space: GenomeSpace | None = None) -> None:
        self.sampler = sampler
        self.name = name
        self.space = space

    def ask(self, archive: GridArchive, n: int, rng: np.random.Generator) -> Proposal:
        poses, ok = self.sampler(n, rng)
        genomes = None if self.space is None else self.space.from_poses(poses)
        return Proposal(poses=poses, ok=ok, genomes=genomes)


@dataclass
class Bandit:
    """UCB1 over emitters, on the reward "new robust cells + ``w_success`` × new successful cells, per
    simulated trial", over a sliding window of the last ``window`` pulls of each arm."""

    arms: int
    c: float = 0.5
    w_success: float = 0.25
    window: int = 20
    rewards: list = field(default_factory=list)

    def __post_init__(self) -> None:
        self.rewards = [[] for _ in range(self.arms)]

    def choose(self, chunks: int) -> np.ndarray:
        counts = np.array([len(r) for r in self.rewards], float)
        means = np.array([np.mean(r) if r else 0.0 for r in self.rewards])
        picks = np.empty(chunks, np.int64)
        for i in range(chunks):
            untried = np.flatnonzero(counts == 0)
            if len(untried):
                a = int(untried[0])
            else:
                total = counts.sum()
                scale = max(means.max(), 1e-9)
                ucb = means / scale + self.c * np.sqrt(2.0 * np.log(total) / counts)
                a = int(np.argmax(ucb))
            picks[i] = a
            counts[a] += 1  # a virtual pull, so one generation spreads over arms
        return picks

    def update(self, arm: int, reward: float) -> None:
        r = self.rewards[arm]
        r.append(float(reward))
        if len(r) > self.window:
            del r[0]


class Scheduler:
    """Asks its emitters for one generation of ``batch_size`` proposals and tells them the outcome.

    With one emitter it gets the whole batch; with several, the batch is cut into ``chunks``
    equal parts and a :class:`Bandit` (``bandit=True``) or a round-robin split assigns them.
    """

    def __init__(self, archive: GridArchive, emitters: list[Emitter], *, batch_size: int = 500, bandit: bool = False, chunks: int = 10, bandit_c: float = 0.5) -> None:
        if not emitters:
            raise ConfigError("a scheduler needs at least one emitter")
        self.archive = archive
        self.emitters = list(emitters)
        self.batch_size = int(batch_size)
        self.chunks = int(chunks)
        self.bandit = Bandit(len(emitters), c=bandit_c) if bandit and len(emitters) > 1 else None
        self.pulls = np.zeros(len(emitters), np.int64)

    def ask(self, rng: np.random.Generator, n: int | None = None) -> Proposal:
        n = self.batch_size if n is None else int(n)
        k = len(self.emitters)
        if k == 1:
            sizes = {0: n}
        else:
            chunks = max(1, min(self.chunks, n))
            arms = self.bandit.choose(chunks) if self.bandit else np.arange(chunks) % k
            base, extra = divmod(n, chunks)
            sizes = {}
            for i, a in enumerate(arms):
                sizes[int(a)] = sizes.get(int(a), 0) + base + (1 if i < extra else 0)
        parts = []
        for a in sorted(sizes):
            if sizes[a] <= 0:
                continue
            p = self.emitters[a].ask(self.archive, sizes[a], rng)
            p.emitter = np.full(len(p), a, np.int64)
            parts.append(p)
            self.pulls[a] += 1
        dim = self.archive.genome_dim
        return Proposal.concatenate(parts, dim)

    def tell(self, proposal: Proposal, result: AddResult, trials: np.ndarray) -> None:
        """Feedback for the rows of ``proposal`` that were evaluated (``trials`` per row)."""
        for a, em in enumerate(self.emitters):
            rows = np.flatnonzero(proposal.emitter == a)
            if len(rows) == 0:
                continue
            sub = AddResult(result.cells[rows], result.status[rows], result.new_success[rows], result.new_robust[rows])
            em.tell(self.archive, proposal.select(rows), sub)
            if self.bandit is not None:
                spent = max(float(trials[rows].sum()), 1.0)
                gain = sub.new_robust.sum() + self.bandit.w_success * sub.new_success.sum()
                self.bandit.update(a, gain / spent)
