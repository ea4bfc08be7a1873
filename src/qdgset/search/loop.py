"""The search loop: ask a generation, screen it, simulate it, insert it, tell the emitters; until the budget.

Budget accounting (docs/method.md): ``evaluations_total`` counts every simulated trial — the nominal
trial of every pose handed to the simulator, invalid (penetrating) poses included, and every
domain-randomised re-trial. ``evaluations_valid_first`` is the reference's count: nominal trials
of valid poses. Proposals dropped *before* simulation by geometry alone cost nothing and are
counted apart: genomes without a pose (no antipodal partner), wrists outside the archive cube (they
have no cell), and — with ``skip_robust_cells`` — wrists in a cell whose elite is already robust
(a robust elite has the maximal rank, fitness 2 and k/k re-trials held, so no newcomer can replace
it). No collision query is made outside the simulator: a penetrating pose is an invalid pose, which
docs/method.md counts as a trial, so screening poses with ``Evaluator.collides`` first would change no
count (the evaluator already runs that query before any stepping and simulates nothing for them);
it would only hide invalid poses from the budget, which we do not do.

Domain-randomised re-trials (``robust_k`` per grasp, "holds in k of k"), ``dr_policy``:

- ``success`` (the reference): every success gets ``robust_k`` re-trials;
- ``fit2``: only successes that survived both shakes (the only ones that can be robust);
- ``lazy``: ``fit2`` minus those whose cell already holds a robust elite (they cannot enter it);
  where several rows simulated together (one chunk, below) share a cell, they get their re-trials
  one after the other (in batch order) until one is robust.

With ``fit2``/``lazy`` the nominal trial runs first and the chosen poses are evaluated again with
re-trials; the nominal trial is deterministic, so its repeat is not counted again (only the
``robust_k`` re-trials are). Rows without re-trials keep ``quality`` NaN and ``robust`` 0.
``dr_early_exit`` stops a pose's re-trials at its first drop (it cannot be robust any more): the
``robust`` labels are those of the full set, only fewer re-trials are spent and counted, and
``quality`` is the fraction held of the re-trials run (see :func:`retrial_labels`).

Under a sequential robust label (``qdg-shake@4``, :mod:`qdgset.sim.label`) a grasp's re-trials
always stop when its test is decided (whatever ``dr_early_exit`` says), ``dr_policy="success"``
tests every success that way, and the search decides with its object's own prior, fitted to its
re-trials before every generation (:meth:`Search._refit`); at the end every grasp labelled robust
is re-tested under the final prior before it is written (:meth:`Search._settle`, counted as
``final_dr_retrials``, which may take the total a few re-trials past the budget).

``insert_chunk`` > 0 screens, simulates and inserts a generation in chunks of that many rows, each
chunk screened against the archive the previous chunks left (0: the whole generation at once).

``final_dr`` > 0 re-labels every elite of the final success archive with that many re-trials
(quality = fraction held); re-trials already run for an elite are reused (the noise of re-trial
``j`` depends only on (seed, pose, j)) and only new ones are counted. The loop reserves that cost:
it stops when spent + the final pass's cost would exceed the budget. The last generation is cut
so that its expected cost fits the budget; the total may still overshoot by a few re-trials.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from qdgset.errors import ConfigError
from qdgset.search.archive import OUTSIDE, REJECTED, AddResult, GridArchive
from qdgset.search.emitters import Proposal, Scheduler
from qdgset.search.records import DR_POLICIES, Counters, GenerationReport, LoopSettings, SearchLog, SearchResult
from qdgset.search.spaces import GenomeSpace
from qdgset.sim.engine import TrialEngine
from qdgset.sim.label import ROBUST, UNDECIDED, RobustRule, fit_prior
from qdgset.sim.poses import check_poses

#: The label columns the re-trials set (qdgset.search.loop.retrial_labels).
RETRIAL_KEYS = ("robust", "quality", "dr_holds", "dr_trials", "hold_estimate", "hold_lower")

# re-exported: the loop's settings and records live in qdgset.search.records
__all__ = ["DR_POLICIES", "Counters", "GenerationReport", "LoopSettings", "Search", "SearchLog", "SearchResult", "retrial_labels"]


def retrial_labels(evaluator: TrialEngine, poses: np.ndarray, seed: int, k: int, *, early_exit: bool = False,
                   rule: RobustRule | None = None) -> dict[str, np.ndarray]:
    """``robust``, ``quality``, ``dr_holds``, ``dr_trials``, ``hold_estimate``, ``hold_lower`` of poses
    known to have survived both shakes, from up to ``k`` randomised re-trials each — the same values
    ``evaluate(poses, seed=seed, dr_trials=k)`` gives them.

    ``early_exit``: run re-trial ``j`` only for the poses whose robust label is still undecided after
    re-trials ``0 .. j-1`` (:attr:`TrialEngine.label_rule`: k of k stops at the first drop; the
    sequential label as soon as it is decided). ``robust`` is unchanged, because re-trial ``j``'s
    noise depends only on (seed, pose, j) and the rule reads re-trials in index order;
    ``dr_trials`` is then the number of re-trials actually run and ``quality`` = held / run.

    Runs the engine's re-trial stage (``retrials`` of :class:`qdgset.sim.engine.TrialEngine`)
    directly, which skips re-running the nominal trial. ``rule``: the label's rule (default the
    engine's; a search passes its object's prior, :meth:`Search._refit`).
    """
    n = len(poses)
    fn = evaluator.retrials
    rule = evaluator.label_rule if rule is None else rule
    if n:
        if early_exit:
            holds = np.zeros((n, k), bool)
            ran = np.zeros(n, np.int16)
            alive = np.arange(n)
            for j in range(k):
                if len(alive) == 0:
                    break
                h = np.asarray(fn(poses[alive], seed, 1, j)[0], bool).reshape(-1)
                holds[alive, j] = h
                ran[alive] += 1
                st = rule.status(holds[alive].sum(axis=1), ran[alive])
                alive = alive[st == UNDECIDED]
        else:
            holds = np.asarray(fn(poses, seed, k)[0], bool).reshape(n, k)
            ran = np.full(n, k, np.int16)
        held = holds.sum(axis=1)
        # the decision reads the re-trials run, in order (those not run were never needed)
        robust = np.zeros(n, bool)
        for m in np.unique(ran):
            rows = ran == m
            robust[rows] = rule.decide(holds[rows, :m])[0]
        return {
            "robust": robust.astype(np.int8),
            "quality": held / np.maximum(ran, 1),
            "dr_holds": held.astype(np.int16),
            "dr_trials": ran,
            "hold_estimate": rule.estimate(held, ran),
            "hold_lower": rule.lower(held, ran),
        }
    return {"robust": np.zeros(0, np.int8), "quality": np.zeros(0), "dr_holds": np.zeros(0, np.int16),
            "dr_trials": np.zeros(0, np.int16), "hold_estimate": np.zeros(0), "hold_lower": np.zeros(0)}


class Search:
    """One search on one object: ``run()`` loops :meth:`step` until the budget is spent.

    ``initial_genomes`` / ``initial_poses`` seed generation 0 (grasp transfer); with neither,
    generation 0 is ``init_size`` proposals of the first emitter of ``initial``'s scheduler (random
    genomes for the QD methods). Poses given without genomes get the space's best-effort inverse
    (:meth:`GenomeSpace.from_poses`) so that they can be parents. The initial population is
    evaluated in slices of ``insert_chunk`` proposals (the archive sees the same chunks as in one
    piece); it stops early when the budget is spent (a slice never holds more proposals than
    trials are left), or when ``initial_stop(search, n)``, asked after each slice with ``n`` the
    proposals done so far, says True (grasp transfer's marginal-cost stop,
    :mod:`qdgset.pipeline.bootstrap`): the rest is then left unevaluated.
    ``stop_after_initial`` ends the run right after it (then the final DR pass).
    """

    def __init__(
        self,
        evaluator: TrialEngine,
        archive: GridArchive,
        scheduler: Scheduler,
        settings: LoopSettings,
        *,
        seed: int = 0,
        method: str = "search",
        space: GenomeSpace | None = None,
        initial: Scheduler | None = None,
        initial_genomes: np.ndarray | None = None,
        initial_poses: np.ndarray | None = None,
        stop_after_initial: bool = False,
        initial_stop: Callable[["Search", int], bool] | None = None,
    ) -> None:
        self.ev = evaluator
        self.archive = archive
        self.scheduler = scheduler
        self.initial = initial or scheduler
        self.settings = settings
        self.seed = int(seed)
        self.method = method
        self.space = space
        self.rng = np.random.default_rng([self.seed, 0x5EA2C4])
        self.counters = Counters()
        self.log = SearchLog()
        self.history: list[GenerationReport] = []
        self.initial_genomes = initial_genomes
        self.initial_poses = initial_poses
        self.stop_after_initial = stop_after_initial
        self.initial_stop = initial_stop
        self._t0: float | None = None
        self._stall = 0
        self._done = False
        self._cell_dr = np.zeros(archive.cells, np.int64)  # re-trials already run for each cell's elite
        self._unstable0 = int(evaluator.unstable_rollouts)  # the engine's count when this search began
        #: the robust label's rule: the engine's, and under a sequential label its object's own prior
        #: once enough grasps were re-tried (:meth:`_refit`)
        self.rule: RobustRule = evaluator.label_rule

    # ------------------------------------------------------------------ budget
    @property
    def spent(self) -> int:
        return self.counters.evaluations_total

    def final_reserve(self) -> int:
        """Re-trials the final DR pass would add for the current success archive."""
        k = self.settings.final_dr
        if k <= 0:
            return 0
        cells = self.archive.elites(success_only=True)
        return int(np.maximum(k - self._cell_dr[cells], 0).sum())

    @property
    def done(self) -> bool:
        return self._done

    # ------------------------------------------------------------------ evaluation
    def _evaluate(self, poses: np.ndarray, cells: np.ndarray) -> tuple[dict, np.ndarray]:
        """Labels and trials spent per pose. The simulator is called in slices of ``eval_chunk``
        poses (outcomes do not depend on the slicing; it bounds memory: the engine builds one model
        copy per randomised re-trial of a slice)."""
        s = self.settings
        rule = self.rule
        sequential = rule.kind != "k-of-k"  # a sequential label takes its re-trial cap from the protocol
        k = rule.trials_cap if sequential else s.robust_k
        step = max(1, int(s.eval_chunk))

        def sliced(fn, x: np.ndarray) -> dict:
            parts = [fn(x[a : a + step]) for a in range(0, len(x), step)]
            return {key: np.concatenate([np.asarray(p[key]) for p in parts]) for key in parts[0]}

        if k == 0 or (s.dr_policy == "success" and not sequential):
            labels = sliced(lambda x: self.ev.evaluate(x, seed=self.seed, dr_trials=k).labels(), poses)
            trials = 1 + labels["dr_trials"].astype(np.int64)  # the nominal trial and its re-trials
            self.counters.nominal_trials += len(poses)
            self.counters.dr_retrials += int(trials.sum()) - len(poses)
        else:
            labels = sliced(lambda x: self.ev.evaluate(x, seed=self.seed, dr_trials=0).labels(), poses)
            trials = np.ones(len(poses), np.int64)
            self.counters.nominal_trials += len(poses)
            fit2 = labels["fitness"] == 2
            # the reference policy under a sequential label: every success is tested, stopped when decided
            need = np.asarray(labels["success"], bool) if s.dr_policy == "success" else fit2.copy()
            if s.dr_policy == "lazy":
                need &= ~self.archive.robust[cells]
            labels["robust"] = np.zeros(len(poses), np.int8)
            for key in RETRIAL_KEYS[1:]:
                labels[key] = labels[key].copy()
            early = s.dr_early_exit or sequential
            pending = np.flatnonzero(need)
            while len(pending):
                if s.dr_policy == "lazy":
                    # one candidate per cell at a time: a cell that turned robust needs no more
                    _, first = np.unique(cells[pending], return_index=True)
                    idx = pending[np.sort(first)]
                else:
                    idx = pending
                l2 = sliced(lambda x: retrial_labels(self.ev, x, self.seed, k, early_exit=early, rule=rule), poses[idx])
                l2["robust"] = (np.asarray(l2["robust"], bool) & fit2[idx]).astype(np.int8)
                for key in RETRIAL_KEYS:
                    labels[key][idx] = l2[key]
                trials[idx] += l2["dr_trials"].astype(np.int64)
                self.counters.dr_retrials += int(l2["dr_trials"].sum())
                rest = np.setdiff1d(pending, idx)
                done = cells[idx][l2["robust"] == 1]
                pending = rest[~np.isin(cells[rest], done)]
        self.counters.evaluations_total += int(trials.sum())
        self.counters.evaluations_valid_first += int(np.asarray(labels["valid"], bool).sum())
        self.counters.unstable_rollouts = int(self.ev.unstable_rollouts) - self._unstable0
        return labels, trials

    def _process(self, prop: Proposal, generation: int, scheduler: Scheduler | None) -> int:
        """Screen, simulate and insert one batch of proposals, in chunks of ``insert_chunk`` rows
        (each chunk screened against the archive as the previous chunks left it); tell the
        scheduler once; return how many were simulated."""
        n = len(prop)
        full = AddResult(
            cells=np.full(n, -1, np.int64),
            status=np.full(n, OUTSIDE, np.int8),
            new_success=np.zeros(n, bool),
            new_robust=np.zeros(n, bool),
        )
        trials_all = np.zeros(n, np.int64)
        step = int(self.settings.insert_chunk or n) or 1
        simulated = 0
        for a in range(0, n, step):
            rows = np.arange(a, min(n, a + step))
            simulated += self._process_chunk(prop.select(rows), rows, generation, full, trials_all)
        if scheduler is not None:
            scheduler.tell(prop, full, trials_all)
        return simulated

    def _process_chunk(self, prop: Proposal, at: np.ndarray, generation: int, full: AddResult, trials_all: np.ndarray) -> int:
        arch = self.archive
        cells = arch.index_of(prop.poses[:, :3, 3])
        keep = prop.ok & (cells >= 0)
        self.counters.dropped_no_pose += int((~prop.ok).sum())
        self.counters.dropped_outside += int((prop.ok & (cells < 0)).sum())
        if self.settings.skip_robust_cells:
            robust_cell = keep & arch.robust[np.maximum(cells, 0)]
            self.counters.dropped_robust_cell += int(robust_cell.sum())
            keep &= ~robust_cell
        full.cells[at] = cells
        full.status[at] = np.where(cells < 0, OUTSIDE, REJECTED)
        rows = np.flatnonzero(keep)
        if len(rows) == 0:
            return 0
        sub = prop.select(rows)
        labels, trials = self._evaluate(sub.poses, cells[rows])
        genomes = sub.genomes if sub.genomes is not None else np.full((len(rows), arch.genome_dim), np.nan)
        emitter = sub.emitter if sub.emitter is not None else np.full(len(rows), -1, np.int64)
        ids = self.log.append(sub.poses, genomes, labels, trials, generation, emitter)
        res = arch.add(sub.poses, labels, self.rng, genomes=genomes, sample_ids=ids)
        changed = np.unique(res.cells[res.status > 0])
        self._cell_dr[changed] = np.asarray(labels["dr_trials"])[arch.sample[changed] - ids[0]]
        full.status[at[rows]] = res.status
        full.new_success[at[rows]] = res.new_success
        full.new_robust[at[rows]] = res.new_robust
        trials_all[at[rows]] = trials
        return len(rows)

    def _report(self, generation: int, evaluated: int) -> GenerationReport:
        st = self.archive.stats()
        rep = GenerationReport(
            generation=generation,
            evaluated=evaluated,
            evaluations_total=self.counters.evaluations_total,
            evaluations_valid_first=self.counters.evaluations_valid_first,
            filled=st.filled,
            successful=st.successful,
            robust=st.robust,
            qd_score=st.qd_score,
            elapsed_s=time.perf_counter() - self._t0,
        )
        self.history.append(rep)
        return rep

    # ------------------------------------------------------------------ steps
    def _initial_proposal(self) -> Proposal:
        parts = []
        dim = self.archive.genome_dim
        if self.initial_genomes is not None:
            if self.space is None:
                raise ConfigError(f"method {self.method} has no genome space; seed it with poses instead")
            g = self.space.check(self.initial_genomes)
            poses, ok = self.space.to_poses(g)
            parts.append(Proposal(poses=poses, ok=ok, genomes=g))
        if self.initial_poses is not None:
            poses = check_poses(self.initial_poses)
            g = self.space.from_poses(poses) if self.space is not None else None
            parts.append(Proposal(poses=poses, ok=np.ones(len(poses), bool), genomes=g))
        if not parts:
            n = min(self.settings.init_size, self.settings.budget)
            if n == 0:
                return Proposal.concatenate([], dim)
            p = self.initial.ask(self.rng, n)
            p.emitter = np.full(len(p), -1, np.int64)
            return p
        prop = Proposal.concatenate(parts, dim)
        prop.emitter = np.full(len(prop), -1, np.int64)
        return prop

    def step(self) -> GenerationReport | None:
        """Run one generation (generation 0 = the initial population); None when finished."""
        if self._done:
            return None
        if self._t0 is None:
            self._t0 = time.perf_counter()
        s = self.settings
        gen = self.counters.generations
        if gen == 0:
            prop = self._initial_proposal()
            evaluated = 0
            bs = max(1, int(s.insert_chunk or s.batch_size))  # the chunks _process cuts it into anyway
            a = 0
            while a < len(prop):
                # the budget binds here too (a prior's or a transfer's population may cost more than
                # it): no slice holds more proposals than trials are left, none starts once it is spent
                left = s.budget - self.spent - self.final_reserve()
                if left <= 0:
                    break
                b = min(len(prop), a + min(bs, left))
                evaluated += self._process(prop.select(np.arange(a, b)), 0, None)
                if self.initial_stop is not None and b < len(prop) and self.initial_stop(self, b):
                    break
                a = b
            self.counters.generations = 1
            if self.stop_after_initial:
                self._done = True
            return self._report(0, evaluated)
        remaining = s.budget - self.spent - self.final_reserve()
        if remaining <= 0:
            self._done = True
            return None
        self._refit()
        last = self.history[-1] if self.history else None
        cost = 1.0
        if last is not None and last.evaluated and len(self.history) >= 2:
            cost = max(1.0, (last.evaluations_total - self.history[-2].evaluations_total) / last.evaluated)
        elif last is not None and last.evaluated:
            cost = max(1.0, last.evaluations_total / last.evaluated)
        n = int(min(s.batch_size, max(1, np.floor(remaining / cost))))
        prop = self.scheduler.ask(self.rng, n)
        evaluated = self._process(prop, gen, self.scheduler)
        self.counters.generations += 1
        self._stall = 0 if evaluated else self._stall + 1
        if self._stall >= s.stall_generations:
            self._done = True  # every proposal was screened out for too long: nothing left to simulate
        return self._report(gen, evaluated)

    def _finalize(self, samples: dict) -> None:
        """The final DR pass over the success archive (``final_dr`` > 0), on the frozen log.

        Under a sequential label an elite gets at least the re-trials its decision already took, so
        that the pass never undoes a decision (re-trial j's noise is the same; more re-trials only
        sharpen the estimate)."""
        k = self.settings.final_dr
        cells = self.archive.elites(success_only=True)
        if k <= 0 or len(cells) == 0:
            return
        rows = self.archive.sample[cells]
        if self.ev.label_rule.kind != "k-of-k":
            k = max(k, int(samples["labels"]["dr_trials"][rows].max()))
        step = max(1, int(self.settings.eval_chunk))
        parts = [self.ev.evaluate(self.archive.pose[cells[a : a + step]], seed=self.seed, dr_trials=k).labels() for a in range(0, len(cells), step)]
        lab = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
        new = np.maximum(lab["dr_trials"].astype(np.int64) - samples["labels"]["dr_trials"][rows], 0)
        self.counters.final_dr_retrials += int(new.sum())
        self.counters.evaluations_total += int(new.sum())
        for key in RETRIAL_KEYS:
            samples["labels"][key][rows] = lab[key]
        samples["trials"][rows] += new
        self.archive.quality[cells] = lab["quality"]
        self.archive.estimate[cells] = lab["hold_estimate"]
        self.archive.robust[cells] = lab["robust"].astype(bool)
        self._cell_dr[cells] = lab["dr_trials"]
        self.counters.unstable_rollouts = int(self.ev.unstable_rollouts) - self._unstable0

    def _refit(self, holds: np.ndarray | None = None, trials: np.ndarray | None = None) -> None:
        """Under a sequential label, the object's own prior (docs/protocols.md, "The robust label"):
        a Beta prior fitted to every re-trial this search has run so far
        (:func:`qdgset.sim.label.fit_prior`; the protocol's until 30 grasps were re-tried). Called
        before every generation, so a search's decisions depend only on its own history."""
        base = self.ev.label_rule
        if base.kind == "k-of-k":
            return
        if holds is None:
            holds = np.concatenate(self.log.labels["dr_holds"]) if self.log.labels["dr_holds"] else np.zeros(0)
            trials = np.concatenate(self.log.labels["dr_trials"]) if self.log.labels["dr_trials"] else np.zeros(0)
        a, b, used = fit_prior(holds, trials, (base.prior_a, base.prior_b))
        if (a, b) != (base.prior_a, base.prior_b):
            self.rule = base.with_prior(a, b, f"object ({used} grasps)")

    def _settle(self, samples: dict) -> None:
        """The end of a search under a sequential label: the object's prior fitted to all its
        re-trials, and every grasp labelled robust re-tested under it before it is written as robust.
        A grasp decided under an earlier prior whose test is still open under this one gets its next
        re-trials (j = n, n+1, ..., the same noise any run of re-trial j gets) until the test decides
        or reaches its cap; one the final prior decides against loses the label. Every row's hold
        estimate and bound then come from the final prior; the archive follows. These re-trials are
        counted like any other (``final_dr_retrials``)."""
        if self.ev.label_rule.kind == "k-of-k":
            return
        lab = samples["labels"]
        self._refit(np.asarray(lab["dr_holds"]), np.asarray(lab["dr_trials"]))
        rule = self.rule
        h = np.asarray(lab["dr_holds"], np.int64).copy()
        n = np.asarray(lab["dr_trials"], np.int64).copy()
        rob = np.flatnonzero(np.asarray(lab["robust"]) == 1)
        st = rule.status(h[rob], n[rob])
        open_ = rob[(st == UNDECIDED) & (n[rob] < rule.trials_cap)]
        extra = np.zeros(len(n), np.int64)
        while len(open_):
            held = self._next_retrials(samples["poses"], open_, n)
            h[open_] += held
            n[open_] += 1
            extra[open_] += 1
            st = rule.status(h[open_], n[open_])
            open_ = open_[st == UNDECIDED]
        robust = np.asarray(lab["robust"]).astype(bool)
        robust[rob] = rule.status(h[rob], n[rob]) == ROBUST
        lab["robust"] = robust.astype(np.asarray(lab["robust"]).dtype)
        lab["dr_holds"] = h.astype(np.asarray(lab["dr_holds"]).dtype)
        lab["dr_trials"] = n.astype(np.asarray(lab["dr_trials"]).dtype)
        tested = n > 0
        lab["quality"] = np.where(tested, h / np.maximum(n, 1), lab["quality"])
        lab["hold_estimate"] = rule.estimate(h, n)
        lab["hold_lower"] = rule.lower(h, n)
        samples["trials"] = samples["trials"] + extra
        samples["settle_trials"] = extra  # per row: the final re-test's share of its trials
        self.counters.final_dr_retrials += int(extra.sum())
        self.counters.evaluations_total += int(extra.sum())
        cells = self.archive.elites()
        rows = self.archive.sample[cells]
        self.archive.robust[cells] = robust[rows]
        self.archive.estimate[cells] = lab["hold_estimate"][rows]
        self.archive.quality[cells] = lab["quality"][rows]
        self._cell_dr[cells] = n[rows]
        self.counters.unstable_rollouts = int(self.ev.unstable_rollouts) - self._unstable0

    def _next_retrials(self, poses: np.ndarray, rows: np.ndarray, n: np.ndarray) -> np.ndarray:
        """Whether each of ``rows`` held its next re-trial (index ``n[row]``), one call per index."""
        out = np.zeros(len(rows), bool)
        for j in np.unique(n[rows]):  # the engine slices each call to bound memory
            at = np.flatnonzero(n[rows] == j)
            out[at] = np.asarray(self.ev.retrials(poses[rows[at]], self.seed, 1, int(j))[0], bool).reshape(-1)
        return out

    def run(self, progress: Callable[[GenerationReport], None] | None = None) -> SearchResult:
        if self._t0 is None:
            self._t0 = time.perf_counter()
        while not self._done:
            rep = self.step()
            if rep is not None and progress is not None:
                progress(rep)
        samples = self.log.freeze(self.archive.genome_dim)
        self._finalize(samples)
        self._settle(samples)
        elapsed = time.perf_counter() - self._t0
        proto = self.ev.protocol
        return SearchResult(
            method=self.method,
            seed=self.seed,
            archive=self.archive,
            samples=samples,
            counters=self.counters,
            history=self.history,
            elapsed_s=elapsed,
            settings=self.settings,
            protocol_id=proto.id,
            protocol_json=proto.to_json(),
            space=None if self.space is None else self.space.name,
            emitter_names=[e.name for e in self.scheduler.emitters],
            emitter_pulls=[int(x) for x in self.scheduler.pulls],
            robust_label=self.rule.to_json(),
        )
