"""The run record: how a grasp file's labels were made, as its ``run/`` attributes (docs/file-format.md,
"``run/`` attributes").

One writer for every producer: ``qdgset evaluate`` (:func:`evaluation_record`), ``qdgset search``,
``qdgset generate`` and ``qdgset bench search`` (:func:`search_record`) and the ACRONYM import
build a :class:`RunRecord`, whose :meth:`RunRecord.attrs` are what the file stores. Every file
therefore carries the same key set, :data:`RUN_KEYS`, plus those of :data:`OPTIONAL_RUN_KEYS` that
apply to it (lineage, a non-Panda gripper, a bootstrap, the task).

Files written before the record (``run/record_version`` absent) keep reading: :func:`normalize_run`
maps their keys onto the record's (:data:`RUN_ALIASES`: ``qdgset search`` wrote ``protocol_json``,
``counters`` and ``archive``; ``qdgset generate`` wrote ``dr_trials`` and ``quality_trials``), so
every reader sees one vocabulary.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from qdgset import code_version

if TYPE_CHECKING:  # annotations only: reading a grasp file must not load the search and the simulator
    from qdgset.grippers.spec import GripperSpec
    from qdgset.search.records import SearchResult
    from qdgset.sim.protocol import Protocol
    from qdgset.sim.results import TrialResults

#: Version of the record's key set, stored as ``run/record_version``.
RECORD_VERSION = 3
#: Attributes every grasp file written by this version carries (docs/file-format.md).
RUN_KEYS = (
    "record_version", "method", "engine", "protocol", "protocol_settings", "seed", "code_version",
    "evaluations_total", "evaluations_valid_first", "elapsed_s", "budget", "space", "robust_k", "final_dr",
    "dr_policy", "keep", "search_counters", "archive_stats", "history", "emitters", "gripper", "source",
    "settings_hash", "decomposition", "robust_label",
)
#: Attributes a file carries only where they apply.
OPTIONAL_RUN_KEYS = (
    "gripper_json",  # a gripper other than the Panda: its whole spec
    "core_object", "augmentation", "bootstrap_from", "bootstrap_population", "transfer",  # lineage
    "task",  # qdgset generate: the object's task (qdgset.pipeline.objecttask.ObjectTask) as JSON
    "prior",  # search --prior: the model file and what the learned bootstrap chose (JSON)
    "acronym_file", "acronym_scale",  # qdgset import-acronym
    "subset_min_quality", "merged_from",  # qdgset subset / merge
)
#: Keys of files written before the record -> the record's key.
RUN_ALIASES = {"protocol_json": "protocol_settings", "counters": "search_counters", "archive": "archive_stats"}


@dataclass
class RunRecord:
    """The ``run/`` attributes of one grasp file. Units: seconds; counts are simulated trials."""

    method: str  # a search method, evaluate:ENGINE, acronym-import or acronym-relabel
    protocol: str  # NAME@VERSION, or acronym-flex for FleX's labels
    protocol_settings: str  # JSON: every setting of the protocol ("{}" for FleX's labels)
    seed: int
    evaluations_total: int  # every simulated trial, invalid poses and re-trials included
    evaluations_valid_first: int  # first trials of valid poses (QDG-6DoF's count)
    elapsed_s: float
    engine: str = "mujoco"  # mujoco, pybullet or flex
    budget: int = 0  # simulated trials allowed; 0 = none (given poses were evaluated)
    space: str = ""  # the genome space; empty for samplers and evaluations
    robust_k: int = 0  # k of the k-of-k robust label (protocols @1-@3)
    final_dr: int = 0  # re-trials of every success at the end (evaluate: per success); 0 = none
    dr_policy: str = "success"  # which successes were re-tried during the search
    keep: str = "all"  # which rows were written: archive, archive+negatives or all
    search_counters: dict = field(default_factory=dict)  # the counters of the search or evaluation
    archive_stats: dict = field(default_factory=dict)  # the final archive: counts and grid
    history: list = field(default_factory=list)  # per generation: counts, no wall times
    emitters: dict = field(default_factory=dict)  # emitter name -> batches asked of it
    gripper: str = "panda"
    gripper_json: str | None = None  # only for a gripper other than the Panda
    source: str = ""  # qdgset generate: the object's source kind
    settings_hash: str = ""  # qdgset generate: hash of the job's result settings (checked on resume)
    decomposition: str = ""  # how the collision shape was made: hull or coacd
    code_version: str = ""  # empty: this qdgset's (qdgset.code_version)
    # the robust label's rule as JSON (qdgset.sim.label.RobustRule; record version 3); files
    # written before read as k-of-k with their robust_k (normalize_run)
    robust_label: str = ""
    extra: dict = field(default_factory=dict)  # keys of OPTIONAL_RUN_KEYS

    def attrs(self) -> dict[str, Any]:
        """The ``run/`` attributes: JSON strings for the nested fields, None for those that do not apply."""
        d = asdict(self)
        extra = d.pop("extra")
        unknown = sorted(set(extra) - set(OPTIONAL_RUN_KEYS))
        if unknown:
            raise ValueError(f"run record: {unknown} are not documented optional keys {OPTIONAL_RUN_KEYS}")
        for key in ("search_counters", "archive_stats", "emitters"):
            d[key] = json.dumps(d[key], sort_keys=True, default=_json_default)
        d["history"] = json.dumps(d["history"], default=_json_default)
        d["code_version"] = d["code_version"] or code_version()
        d["record_version"] = RECORD_VERSION
        return {**d, **extra}


def _json_default(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)


def gripper_record(gripper: GripperSpec) -> dict[str, Any]:
    """``gripper`` and, for any gripper but the Panda, ``gripper_json`` (the Panda's spec is the built-in one)."""
    return {"gripper": gripper.name, "gripper_json": None if gripper.name == "panda" else gripper.to_json()}


def gripper_fields(gripper: GripperSpec) -> dict[str, Any]:
    """``GraspSet`` keyword arguments recording the gripper (ACRONYM's gripper/type and configuration)."""
    return {"gripper_type": gripper.acronym_type, "gripper_configuration": round(gripper.max_opening, 9)}


def hand_block(engine, poses: np.ndarray) -> dict[str, Any] | None:
    """``GraspSet.hand`` for ``poses`` searched with a hand (its engine's :meth:`joint_record`:
    synergy and the pre-grasp, grasp and squeeze joint vectors, with the joint and synergy names);
    None for a parallel-jaw gripper, whose files carry no hand data."""
    if not getattr(engine.gripper, "hand_genes", ()):
        return None
    hand = engine.gripper
    return {**engine.joint_record(poses), "joint_names": hand.joints, "synergy_names": tuple(s.name for s in hand.synergies)}


def history_rows(result: SearchResult) -> list[dict]:
    """Per-generation counts of a search without wall times (a resumed run writes the same file)."""
    return [{k: v for k, v in g.as_dict().items() if k != "elapsed_s"} for g in result.history]


def archive_record(result: SearchResult) -> dict[str, Any]:
    """The final archive's counts and its grid (cell size and side in m, centre in the object frame)."""
    a = result.archive
    return {**a.stats().as_dict(), "cell_size": float(a.cell_size), "side": float(a.side),
            "center": np.asarray(a.center, float).tolist()}


def search_record(
    result: SearchResult,
    gripper: GripperSpec,
    *,
    elapsed_s: float,
    budget: int,
    keep: str,
    decomposition: str = "",
    source: str = "",
    settings_hash: str = "",
    extra: Mapping[str, Any] | None = None,
) -> RunRecord:
    """The record of a search (``qdgset search``, each object of ``qdgset generate``, ``bench search``)."""
    s = result.settings
    return RunRecord(
        method=result.method,
        protocol=result.protocol_id,
        protocol_settings=result.protocol_json,
        seed=int(result.seed),
        evaluations_total=int(result.counters.evaluations_total),
        evaluations_valid_first=int(result.counters.evaluations_valid_first),
        elapsed_s=float(elapsed_s),
        budget=int(budget),
        space=result.space or "",
        robust_k=int(s.robust_k),
        robust_label=result.robust_label,
        final_dr=int(s.final_dr),
        dr_policy=str(s.dr_policy),
        keep=keep,
        search_counters=result.counters.as_dict(),
        archive_stats=archive_record(result),
        history=history_rows(result),
        emitters=dict(zip(result.emitter_names, (int(x) for x in result.emitter_pulls))),
        **gripper_record(gripper),
        source=source,
        settings_hash=settings_hash,
        decomposition=decomposition,
        extra=dict(extra or {}),
    )


def evaluation_record(
    results: TrialResults,
    protocol: Protocol,
    gripper: GripperSpec,
    *,
    engine: str,
    seed: int,
    dr_trials: int,
    robust_k: int,
    elapsed_s: float,
    unstable_rollouts: int = 0,
    method: str | None = None,
    decomposition: str = "",
    source: str = "",
    extra: Mapping[str, Any] | None = None,
) -> RunRecord:
    """The record of an evaluation of given poses (``qdgset evaluate``, an ACRONYM re-labelling):
    every pose once, ``dr_trials`` re-trials per success."""
    counters = {
        "evaluations_total": int(results.trials.sum()),
        "evaluations_valid_first": int(results.valid.sum()),
        "nominal_trials": int(len(results)),
        "dr_retrials": int(results.dr_trials.sum()),
        "simulated_steps": int(results.steps.sum()),
        "unstable_rollouts": int(unstable_rollouts),
    }
    return RunRecord(
        method=method or f"evaluate:{engine}",
        protocol=protocol.id,
        protocol_settings=protocol.to_json(),
        seed=int(seed),
        evaluations_total=counters["evaluations_total"],
        evaluations_valid_first=counters["evaluations_valid_first"],
        elapsed_s=float(elapsed_s),
        engine=engine,
        robust_k=int(robust_k),
        robust_label=protocol.label_rule(robust_k).to_json(),
        final_dr=int(dr_trials),
        search_counters=counters,
        **gripper_record(gripper),
        decomposition=decomposition,
        source=source,
        extra=dict(extra or {}),
    )


def normalize_run(run: Mapping[str, Any]) -> dict[str, Any]:
    """``run/`` attributes in the record's vocabulary: older files' keys (:data:`RUN_ALIASES`, and
    ``qdgset generate``'s ``dr_trials``/``quality_trials``) renamed, the rest unchanged."""
    out = dict(run)
    if "record_version" in out:
        return _with_label(out)
    for old, new in RUN_ALIASES.items():
        if old in out and new not in out:
            out[new] = out.pop(old)
    if "dr_trials" in out and "robust_k" not in out:  # generate's k
        k = out.pop("dr_trials")
        out["robust_k"] = k
        q = out.pop("quality_trials", k)
        out.setdefault("final_dr", 0 if q == k else q)
    return _with_label(out)


def _with_label(out: dict[str, Any]) -> dict[str, Any]:
    """Files written before labels were versioned (record version < 3) used k of k with their
    ``robust_k`` (0 where unknown: robust = both shakes survived)."""
    if not out.get("robust_label"):
        from qdgset.sim.label import RobustRule  # lazy: the record module imports nothing of sim at load

        try:
            k = int(out.get("robust_k", 3))
        except (TypeError, ValueError):
            k = 3
        out["robust_label"] = RobustRule(kind="k-of-k", k=max(0, k)).to_json()
    return out


def protocol_settings_key(run: Mapping[str, Any]) -> str | None:
    """The protocol's settings of a record as canonical JSON (sorted keys), None where absent."""
    pj = normalize_run(run).get("protocol_settings")
    if not isinstance(pj, str) or not pj:
        return None
    try:
        return json.dumps(json.loads(pj), sort_keys=True)
    except ValueError:
        return pj
