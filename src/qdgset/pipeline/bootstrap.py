"""Grasp transfer (QDGset's bootstrapping): a core object's grasps seed its augmentations.

An augmentation scales the core mesh by ``D = diag(a1, a2, a3)`` about the centre ``c`` of its
bounding box, in the core's mesh frame (:mod:`qdgset.objects.augment`). A grasp is carried over so
that it *follows the deformation*: the pad centre (the gripper's TCP, at ``z = tcp_z`` along the
gripper's approach axis) moves with the surface, the orientation is kept::

    p  = t + tcp_z · R e_z          (pad centre of the core grasp, object frame)
    p' = c + D (p − c)              (where that point goes on the augmented object)
    R' = R,  t' = p' − tcp_z · R e_z

Keeping ``R`` keeps the pose rigid (``D`` is not a rotation, so the frame itself cannot be mapped
through it); moving the pad centre keeps the fingers around the same part of the object.

How a transfer is done is a *variant* (docs/method.md, "Grasp transfer"), named
``BASE[+OPTION...]``:

- base ``paper``: the core's whole success archive, in its file order (QDGset's protocol, kept so
  that its figure can be reproduced); ``robust``: only the core's robust elites; ``ranked``: every
  success ranked by the core's own labels (robust, then survived both shakes, then merely
  successful; by quality within a rank) and evaluated in chunks of 100 until a chunk's trials per
  new robust voxel exceed what the core's own search paid per robust voxel over its second half
  (:func:`search_cost_per_robust`), the marginal-cost stop;
- ``+centre``: each pad centre re-placed on the deformed surface: along the closing axis, midway
  between the two points where the closing line meets the augmented mesh from outside
  (:func:`centre_on_closing_line`; an object stretched across the fingers otherwise pushes one
  finger into it);
- ``+depth``: the approach depth re-fitted: the hand moved along its approach axis so that its
  palm keeps the core grasp's clearance to the surface (:func:`refit_depth`);
- ``+screen``: poses the open hand's collision query already rejects on the augmented object are
  not simulated (a query of the pre-screen, no trial: they are counted in ``screened`` and
  ``collision_queries``, never in the budget; every pose that is simulated is counted);
- ``+search``: after the transfer the method's search goes on until the augmentation's budget
  is spent (its parents are then drawn among the transferred robust voxels at once); without it
  the search stops right after the transfer (the paper's choice);
- ``+unchanged`` / ``+genome``: instead of moving the pad centre, the core pose unchanged (the
  reference code's choice) or the core genome re-decoded on the augmented object (the method's
  space); only for comparisons.

:data:`DEFAULT_VARIANT` is what ``qdgset generate`` uses, chosen on ``qdgset bench transfer``.
:func:`plan_transfer` maps and screens the poses, :func:`run_transfer` evaluates them (generation 0
of a search) and goes on or stops; its summary says where the transferred trials went
(:func:`transfer_outcomes`). Everything is deterministic for a seed: ray casts and collision
queries are pure functions of the poses and meshes, and the search's noise depends on (seed, pose).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from qdgset.errors import ConfigError
from qdgset.search.geometry import first_hits
from qdgset.search.methods import build_search
from qdgset.search.records import SearchResult

#: How the core's grasps are chosen (see the module docstring).
BASES = ("paper", "robust", "ranked")
#: Options of a variant, in the order a canonical name lists them.
OPTIONS = ("unchanged", "genome", "centre", "depth", "screen", "search")
#: QDGset's bootstrapping: the whole success archive, pad centres moved with D, evaluated once, stopped.
PAPER_VARIANT = "paper"
#: The variant ``qdgset generate`` uses (measured with ``qdgset bench transfer``, docs/method.md).
DEFAULT_VARIANT = "ranked+centre+depth+screen+search"
#: Transferred poses evaluated between two marginal-cost checks (the ``ranked`` base).
RANKED_CHUNK = 100
#: The core's labels a transferred grasp is broken down by: robust; survived both shakes (not robust);
#: merely successful (dropped in a shake).
CORE_CLASSES = ("robust", "survived_shakes", "successful")
#: Where a transferred pose went (:func:`transfer_outcomes`).
OUTCOMES = ("not_transferred", "screened", "skipped", "invalid", "missed", "dropped_in_shakes",
            "dropped_in_retrials", "not_retried", "robust")


@dataclass(frozen=True)
class TransferVariant:
    """A way to transfer grasps (module docstring); ``name`` is its canonical spelling."""

    base: str = "paper"
    mapping: str = "pad-centre"  # pad-centre | unchanged | genome
    centre: bool = False
    depth: bool = False
    screen: bool = False
    search: bool = False

    @property
    def name(self) -> str:
        opts = [] if self.mapping == "pad-centre" else [self.mapping]
        opts += [o for o in ("centre", "depth", "screen", "search") if getattr(self, o)]
        return "+".join([self.base, *opts])


def parse_variant(name: str) -> TransferVariant:
    """The variant a name spells (``default`` → :data:`DEFAULT_VARIANT`); ConfigError if malformed."""
    text = DEFAULT_VARIANT if name in ("default", "", None) else str(name)
    base, *opts = [t.strip() for t in text.split("+")]
    if base not in BASES:
        raise ConfigError(f"transfer variant {text!r}: unknown base {base!r} (known: {', '.join(BASES)})")
    bad = [o for o in opts if o not in OPTIONS]
    if bad or len(set(opts)) != len(opts):
        raise ConfigError(f"transfer variant {text!r}: unknown or repeated option {', '.join(bad) or opts} "
                          f"(known: {', '.join(OPTIONS)})")
    mapping = "pad-centre"
    if "unchanged" in opts and "genome" in opts:
        raise ConfigError(f"transfer variant {text!r}: give unchanged or genome, not both")
    for m in ("unchanged", "genome"):
        if m in opts:
            mapping = m
            if "centre" in opts or "depth" in opts:
                raise ConfigError(f"transfer variant {text!r}: centre and depth re-fit the pad-centre mapping, not {m}")
    return TransferVariant(base=base, mapping=mapping, **{o: o in opts for o in ("centre", "depth", "screen", "search")})


def variant_name(name: str) -> str:
    """The canonical name of a variant (``default`` resolved), checked."""
    return parse_variant(name).name


# ------------------------------------------------------------------------------------ mapping
def transfer_poses(poses: np.ndarray, factors, center, *, tcp_z: float) -> np.ndarray:
    """Map (N,4,4) ``T_object_gripper`` of a core object onto its augmentation ``D = diag(factors)``
    about ``center``: the pad centre (``tcp_z`` m along the approach axis: the gripper's
    ``GripperSpec.tcp_z``) follows ``p' = c + D (p − c)``, the orientation is kept."""
    P = np.array(poses, dtype=np.float64, copy=True).reshape(-1, 4, 4)
    d = np.asarray(factors, dtype=np.float64).reshape(3)
    c = np.asarray(center, dtype=np.float64).reshape(3)
    if len(P) == 0:
        return P
    z = P[:, :3, 2]
    tcp = P[:, :3, 3] + tcp_z * z
    tcp2 = c + (tcp - c) * d
    P[:, :3, 3] = tcp2 - tcp_z * z
    return P


def _hits_from_outside(mesh, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(n,) distance (m) from each origin to the first surface along its unit direction, NaN where
    the ray misses or starts inside the object (its first hit leaves the object: a back face)."""
    hit, pts, faces = first_hits(mesh, origins, directions)
    d = np.full(len(origins), np.nan)
    if hit.any():
        normals = np.asarray(mesh.face_normals)[faces[hit]]
        entering = np.einsum("ij,ij->i", normals, directions[hit]) < 0
        idx = np.flatnonzero(hit)[entering]
        d[idx] = np.einsum("ij,ij->i", pts[idx] - origins[idx], directions[idx])
    return d


def closing_line_hits(poses: np.ndarray, mesh, gripper) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(both found (n,), s+ (n,), s− (n,)): where the line through each pose's pad centre along its
    closing axis ``x`` first meets ``mesh`` coming from just outside the open fingers on either side
    (1 cm beyond half the opening), as signed distances (m) along ``x`` from the pad centre (NaN
    where a side misses, or starts inside the object)."""
    P = np.asarray(poses, float).reshape(-1, 4, 4)
    x = P[:, :3, 0]
    tcp = P[:, :3, 3] + gripper.tcp_z * P[:, :3, 2]
    reach = 0.5 * gripper.max_opening + 0.01
    sp = reach - _hits_from_outside(mesh, tcp + reach * x, -x)
    sm = _hits_from_outside(mesh, tcp - reach * x, x) - reach
    return np.isfinite(sp) & np.isfinite(sm), sp, sm


def centre_on_closing_line(poses: np.ndarray, core_poses: np.ndarray, core_mesh, factors, gripper) -> np.ndarray:
    """``poses`` (the pad-centre mapping of ``core_poses`` through ``D = diag(factors)``) moved along
    their closing axis ``x`` so that the pad centre lies midway between the two points where the
    core grasp's pads met ``core_mesh``, as ``D`` carries them: those points are on the deformed
    surface, and seen along ``x`` they lie at ``κ s±`` from the mapped pad centre, ``κ = xᵀ D x``
    (:func:`closing_line_hits` gives ``s±`` on the core). A grasp whose core contacts are not both
    found is left as it is."""
    P = np.array(poses, dtype=np.float64, copy=True).reshape(-1, 4, 4)
    if len(P) == 0:
        return P
    C = np.asarray(core_poses, float).reshape(-1, 4, 4)
    both, sp, sm = closing_line_hits(C, core_mesh, gripper)
    d = np.asarray(factors, float).reshape(3)
    x = C[:, :3, 0]
    kappa = np.einsum("ij,ij->i", x * d, x)
    shift = np.where(both, 0.5 * kappa * (np.nan_to_num(sp) + np.nan_to_num(sm)), 0.0)
    P[:, :3, 3] += shift[:, None] * P[:, :3, 0]
    return P


#: Where the palm's clearance is measured: rays along the approach axis from the palm plane at
#: these offsets along the closing axis (m; the nearest surface point counts).
PALM_RAYS_X = (-0.02, 0.0, 0.02)


def palm_clearance(poses: np.ndarray, mesh, gripper) -> tuple[np.ndarray, np.ndarray]:
    """((n,) distance (m) along the approach axis from the palm plane (``z = palm_z``) to ``mesh``,
    the smallest over rays at :data:`PALM_RAYS_X`; (n,) the offset of that ray): NaN where every ray
    misses or starts inside the object."""
    P = np.asarray(poses, float).reshape(-1, 4, 4)
    z, x = P[:, :3, 2], P[:, :3, 0]
    palm = P[:, :3, 3] + gripper.palm_z * z
    dist = np.stack([_hits_from_outside(mesh, palm + off * x, z) for off in PALM_RAYS_X], axis=1)
    filled = np.where(np.isfinite(dist), dist, np.inf)
    k = np.argmin(filled, axis=1)
    best = filled[np.arange(len(P)), k]
    return np.where(np.isfinite(best), best, np.nan), np.asarray(PALM_RAYS_X, float)[k]


def refit_depth(poses: np.ndarray, core_poses: np.ndarray, core_mesh, factors, gripper) -> np.ndarray:
    """``poses`` (mapped from ``core_poses`` through ``D = diag(factors)``, orientation kept) moved
    along their approach axis ``z`` so that the palm keeps the core grasp's clearance ``c`` to the
    surface point it faced, as ``D`` carries that point (``h = t + (palm_z + c) z + o x`` on the core):
    seen along ``z`` the point moves by ``(palm_z + c − tcp_z)(zᵀDz − 1) + o xᵀDz`` relative to the
    pad centre. By at most the finger depth (``fingertip_z − palm_z``); grasps without a clearance
    on the core are left as they are."""
    P = np.array(poses, dtype=np.float64, copy=True).reshape(-1, 4, 4)
    if len(P) == 0:
        return P
    C = np.asarray(core_poses, float).reshape(-1, 4, 4)
    c0, off = palm_clearance(C, core_mesh, gripper)
    d = np.asarray(factors, float).reshape(3)
    x, z = C[:, :3, 0], C[:, :3, 2]
    along = gripper.palm_z + c0 - gripper.tcp_z  # the faced point's z relative to the pad centre (core)
    shift = along * (np.einsum("ij,ij->i", z * d, z) - 1.0) + off * np.einsum("ij,ij->i", x * d, z)
    depth = gripper.fingertip_z - gripper.palm_z
    shift = np.where(np.isfinite(c0), np.clip(np.nan_to_num(shift), -depth, depth), 0.0)
    P[:, :3, 3] += shift[:, None] * P[:, :3, 2]
    return P


# ------------------------------------------------------------------------------------ choosing
def core_classes(labels: dict) -> np.ndarray:
    """(n,) index into :data:`CORE_CLASSES` of each core success: 0 robust, 1 survived both shakes
    but not robust, 2 successful only."""
    robust = np.asarray(labels["robust"]).astype(bool)
    fit2 = np.asarray(labels["fitness"]) >= 2
    return np.where(robust, 0, np.where(fit2, 1, 2)).astype(np.int8)


def transfer_order(labels: dict) -> np.ndarray:
    """Indices of the core successes from the likeliest to hold to the least: by core class, then by
    quality (higher first; NaN last), then by row (a stable, deterministic order)."""
    cls = core_classes(labels)
    q = np.asarray(labels.get("quality", np.full(len(cls), np.nan)), float)
    q = np.where(np.isfinite(q), q, -1.0)
    return np.lexsort((np.arange(len(cls)), -q, cls))


def search_cost_per_robust(history: list[dict] | None, *, trials: int = 0, robust: int = 0, tail: float = 0.5) -> float:
    """What the core's own search paid (simulated trials) per new robust voxel over the last
    ``tail`` of its trials, from its per-generation ``history`` (``evaluations_total``, ``robust``);
    without a history, ``trials / robust`` overall. Infinite when it found none there."""
    rows = [(int(h["evaluations_total"]), int(h["robust"])) for h in (history or [])
            if h.get("evaluations_total") is not None and h.get("robust") is not None]
    if len(rows) >= 2:
        e1, r1 = rows[-1]
        e0, r0 = next(((e, r) for e, r in reversed(rows) if e <= e1 * (1 - tail)), rows[0])
        if e1 > e0:
            return (e1 - e0) / (r1 - r0) if r1 > r0 else math.inf
    return trials / robust if robust else math.inf


def core_search_cost(run: dict, robust: int = 0) -> float:
    """:func:`search_cost_per_robust` of a core grasp file's run record (``run/history``, JSON text
    or a list; ``evaluations_total``), ``robust`` its robust grasps for the fallback."""
    hist = run.get("history")
    if isinstance(hist, (str, bytes)):
        try:
            hist = json.loads(hist)
        except ValueError:
            hist = None
    if not isinstance(hist, list):
        hist = None
    return search_cost_per_robust(hist, trials=int(run.get("evaluations_total") or 0), robust=int(robust))


@dataclass
class TransferPlan:
    """The poses to evaluate on the augmented object, in evaluation order, with where they came from.

    ``poses`` (n,4,4) and ``genomes`` (n,G or None) of the candidates; ``source`` (n,) their row
    in the core's success archive and ``cls`` (n,) its core class; ``simulate`` (n,) False where
    the pre-screen rejected the pose; ``stretch`` (n,2): how much D lengthens the grasp's closing
    and approach axes (|D x|, |D z|); ``stop_cost``: the marginal-cost stop (trials per new robust
    voxel; inf: none); ``collision_queries`` made by the screen.
    """

    variant: TransferVariant
    poses: np.ndarray
    source: np.ndarray
    cls: np.ndarray
    simulate: np.ndarray
    stretch: np.ndarray
    genomes: np.ndarray | None = None
    stop_cost: float = math.inf
    collision_queries: int = 0
    extra: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.poses)


def plan_transfer(core_poses: np.ndarray, core_labels: dict, *, factors, center, gripper, variant: str | TransferVariant,
                  core_mesh=None, mesh=None, collides: Callable[[np.ndarray], np.ndarray] | None = None,
                  core_genomes: np.ndarray | None = None, decode: Callable | None = None,
                  stop_cost: float = math.inf) -> TransferPlan:
    """Choose, order, map and screen the core's successes (``core_poses`` (n,4,4), ``core_labels``
    of the success archive) for the augmentation ``D = diag(factors)`` about ``center``.

    ``mesh`` / ``core_mesh``: the augmented and core meshes (for ``centre`` and ``depth``);
    ``collides``: the augmented object's collision query (``screen``); ``decode``: genomes →
    (poses, ok) on the augmented object (``genome``); ``stop_cost``: see :class:`TransferPlan`.
    """
    v = parse_variant(variant) if isinstance(variant, str) else variant
    P = np.asarray(core_poses, float).reshape(-1, 4, 4)
    cls_all = core_classes(core_labels) if len(P) else np.zeros(0, np.int8)
    if v.base == "robust":
        order = np.flatnonzero(cls_all == 0)
    elif v.base == "ranked":
        order = transfer_order(core_labels) if len(P) else np.zeros(0, np.int64)
    else:
        order = np.arange(len(P))
    P = P[order]
    genomes = None if core_genomes is None else np.asarray(core_genomes, float)[order]
    if v.mapping == "unchanged":
        Q = P.copy()
    elif v.mapping == "genome":
        if genomes is None or decode is None:
            raise ConfigError(f"transfer variant {v.name}: needs the core's genomes and the method's genome space")
        Q, ok = decode(genomes)
        order, P, Q, genomes = order[ok], P[ok], Q[ok], genomes[ok]
    else:
        Q = transfer_poses(P, factors, center, tcp_z=gripper.tcp_z)
    if (v.centre or v.depth) and core_mesh is None:
        raise ConfigError(f"transfer variant {v.name}: needs the core mesh")
    if v.centre:
        Q = centre_on_closing_line(Q, P, core_mesh, factors, gripper)
    if v.depth:
        Q = refit_depth(Q, P, core_mesh, factors, gripper)
    simulate = np.ones(len(Q), bool)
    queries = 0
    if v.screen and len(Q):
        if collides is None:
            raise ConfigError(f"transfer variant {v.name}: needs the augmented object's collision query")
        simulate = ~np.asarray(collides(Q), bool)
        queries = len(Q)
    d = np.asarray(factors, float).reshape(3)
    stretch = np.stack([np.linalg.norm(P[:, :3, 0] * d, axis=1), np.linalg.norm(P[:, :3, 2] * d, axis=1)], axis=1) \
        if len(P) else np.zeros((0, 2))
    return TransferPlan(variant=v, poses=Q, source=order, cls=cls_all[order], simulate=simulate, stretch=stretch,
                        genomes=genomes if v.mapping == "genome" else None,
                        stop_cost=stop_cost if v.base == "ranked" else math.inf, collision_queries=queries)


# ------------------------------------------------------------------------------------ running
class MarginalStop:
    """``initial_stop`` of a ranked transfer: stop once the last chunk's simulated trials per new
    robust voxel exceed ``cost`` (a chunk that adds no robust voxel costs infinitely much)."""

    def __init__(self, cost: float) -> None:
        self.cost = float(cost)
        self.last = (0, 0)
        self.stopped_at: int | None = None

    def __call__(self, search: Any, done: int) -> bool:
        spent, robust = int(search.spent), int(np.count_nonzero(search.archive.robust))
        d_t, d_r = spent - self.last[0], robust - self.last[1]
        self.last = (spent, robust)
        if d_t > 0 and (d_r <= 0 or d_t / d_r > self.cost):
            self.stopped_at = int(done)
            return True
        return False


def run_transfer(evaluator, method: str, plan: TransferPlan, *, budget: int, seed: int, batch_size: int = 500,
                 robust_k: int | None = None, final_dr: int = 0, continue_budget: int = 0, threshold: int = 0,
                 progress: Any = None) -> tuple[SearchResult, dict]:
    """Evaluate a plan as generation 0 of ``method``'s search on the augmented object, then stop
    or (``+search``) search on until ``budget`` simulated trials in all (``continue_budget`` > 0:
    that many more trials after the transfer, whatever the variant; the older setting). Returns
    the result and the transfer summary (:func:`transfer_summary` plus where the trials went)."""
    v = plan.variant
    sel = np.flatnonzero(plan.simulate)
    poses = plan.poses[sel]
    init = {"initial_genomes": plan.genomes[sel]} if plan.genomes is not None else {"initial_poses": poses}
    stop = MarginalStop(plan.stop_cost) if math.isfinite(plan.stop_cost) else None
    more = int(continue_budget) > 0
    k = evaluator.robust_k if robust_k is None else int(robust_k)
    if evaluator.label_rule.kind != "k-of-k":
        k = evaluator.label_rule.trials_cap  # a sequential label may take up to its cap per grasp
    search = build_search(method, evaluator, budget=max(1, len(sel) * (1 + max(k, final_dr))), seed=seed,
                          batch_size=batch_size, robust_k=robust_k, stop_after_initial=not (v.search or more),
                          initial_stop=stop, **init, **({"final_dr": int(final_dr)} if final_dr else {}))
    if stop is not None and search.settings.insert_chunk != RANKED_CHUNK:
        search.settings.insert_chunk = RANKED_CHUNK  # the stop is checked after every chunk of this many poses
    rep = search.step()  # generation 0: the transferred poses, whatever they cost
    if progress is not None and rep is not None:
        progress(rep)
    spent0 = int(search.spent)
    if v.search or more:
        search.settings.budget = spent0 + int(continue_budget) if more else max(int(budget), spent0)
    result = search.run(progress)
    used = len(sel) if stop is None or stop.stopped_at is None else stop.stopped_at
    summary = transfer_summary(result.samples["labels"]["success"][result.samples["generation"] == 0], used, threshold)
    summary.update(variant=v.name, candidates=len(plan), screened=int((~plan.simulate).sum()),
                   collision_queries=int(plan.collision_queries), transfer_trials=spent0,
                   stop_cost=None if not math.isfinite(plan.stop_cost) else round(float(plan.stop_cost), 4),
                   outcomes=transfer_outcomes(plan, result, used))
    return result, summary


#: Bins of how much ``D`` lengthens a grasp's closing or approach axis (|D x|, |D z|) in the breakdown.
STRETCH_BINS = ((0.0, 0.8, "shrunk <0.8"), (0.8, 1.2, "kept 0.8-1.2"), (1.2, math.inf, "stretched >1.2"))


def transfer_outcomes(plan: TransferPlan, result: SearchResult, used: int | None = None) -> dict:
    """Where the transferred poses and their trials went: ``poses`` and ``trials`` per core class
    (:data:`CORE_CLASSES`) and outcome (:data:`OUTCOMES`), and ``by_stretch``: poses per outcome in
    each :data:`STRETCH_BINS` bin of the closing and approach axes' stretch.

    ``not_transferred``: left out by the marginal-cost stop; ``screened``: rejected by the
    collision pre-screen (no trial); ``skipped``: not simulated by the search (wrist outside the
    augmented object's archive, or in a voxel already robust); ``invalid``: the open hand cuts into
    the deformed surface; ``missed``: the fingers did not both touch; ``dropped_in_shakes``: held,
    then lost in a shake; ``dropped_in_retrials``: survived both shakes, failed a randomised
    re-trial; ``not_retried``: survived both shakes in a voxel that turned robust meanwhile.
    """
    s = result.samples
    g0 = np.flatnonzero(s["generation"] == 0)
    rows = {np.ascontiguousarray(p).tobytes(): r for p, r in zip(s["poses"][g0], g0)}
    sim_index = np.cumsum(plan.simulate) - 1  # position among the simulated candidates
    used = int(plan.simulate.sum()) if used is None else int(used)
    out, spent = [], []
    for i in range(len(plan)):
        if not plan.simulate[i]:
            o, t = "screened", 0
        elif sim_index[i] >= used:
            o, t = "not_transferred", 0
        else:
            if plan.genomes is not None:
                r = _genome_row(s, g0, plan.genomes[i])
            else:
                r = rows.get(np.ascontiguousarray(plan.poses[i]).tobytes())
            # the trials generation 0 spent on it (a sequential label's final re-test came later)
            t = 0 if r is None else int(s["trials"][r]) - (int(s["settle_trials"][r]) if "settle_trials" in s else 0)
            o = "skipped" if r is None else _outcome(s["labels"], r)
        out.append(o)
        spent.append(t)
    poses = {c: dict.fromkeys(OUTCOMES, 0) for c in CORE_CLASSES}
    trials = {c: dict.fromkeys(OUTCOMES, 0) for c in CORE_CLASSES}
    by_stretch = {axis: {b[2]: dict.fromkeys(OUTCOMES, 0) for b in STRETCH_BINS} for axis in ("closing", "approach")}
    for i, (o, t) in enumerate(zip(out, spent)):
        c = CORE_CLASSES[int(plan.cls[i])]
        poses[c][o] += 1
        trials[c][o] += t
        for j, axis in enumerate(("closing", "approach")):
            label = next(b[2] for b in STRETCH_BINS if b[0] <= plan.stretch[i, j] < b[1])
            by_stretch[axis][label][o] += 1
    return {"poses": poses, "trials": trials, "by_stretch": by_stretch}


def _genome_row(s: dict, g0: np.ndarray, genome: np.ndarray) -> int | None:
    hit = np.flatnonzero(np.all(s["genomes"][g0] == genome, axis=1))
    return int(g0[hit[0]]) if len(hit) else None


def _outcome(lab: dict, r: int) -> str:
    if not lab["valid"][r]:
        return "invalid"
    if not lab["success"][r]:
        return "missed"
    if lab["fitness"][r] < 2:
        return "dropped_in_shakes"
    if lab["robust"][r]:
        return "robust"
    return "dropped_in_retrials" if lab["dr_trials"][r] > 0 else "not_retried"


def transfer_summary(success: np.ndarray, n_transferred: int, threshold: int) -> dict:
    """``transferred`` (poses tried), ``carried_over`` (successes), ``rate``, ``success`` (≥ threshold)."""
    s = int(np.asarray(success, dtype=bool).sum())
    return {
        "transferred": int(n_transferred),
        "carried_over": s,
        "rate": float(s / n_transferred) if n_transferred else 0.0,
        "threshold": int(threshold),
        "success": bool(s >= threshold),
    }
