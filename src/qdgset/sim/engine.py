"""The engine contract: what the search, the pipeline and the benches may call on a trial engine.

Both engines, :class:`qdgset.sim.trial.Evaluator` (MuJoCo) and
:class:`qdgset.sim.pybullet_engine.PyBulletEvaluator`, implement :class:`TrialEngine` under the same
public names; code above ``sim`` uses only these (docs/api.md, "The engine contract"). A new engine
is usable by the search once it has them; ``isinstance(engine, TrialEngine)`` checks the names
(not the signatures).

MuJoCo's own warnings (an unstable rollout's "Nan, Inf or huge value in QACC", for one) are routed
here too: :func:`route_mujoco_warnings` replaces MuJoCo's printer, once per process, by one that
counts unstable rollouts silently (each engine counts the trials they cost in
``unstable_rollouts``; the search records the count with its counters and reports it once) and
hands any other message to Python's :mod:`warnings`, once per distinct text.
"""

from __future__ import annotations

import threading
import warnings
from typing import Protocol as _TypingProtocol, runtime_checkable

import numpy as np

from qdgset.grippers.spec import GripperSpec
from qdgset.objects.prepare import PreparedObject
from qdgset.sim.label import RobustRule
from qdgset.sim.protocol import Protocol
from qdgset.sim.results import TrialResults

__all__ = ["TrialEngine", "route_mujoco_warnings", "mujoco_warning_count"]


@runtime_checkable
class TrialEngine(_TypingProtocol):
    """A trial engine on one prepared object under one protocol (units: metres, kg, s; poses are
    ``T_object_gripper``, (N,4,4), docs/conventions.md)."""

    obj: PreparedObject
    protocol: Protocol
    gripper: GripperSpec
    #: k of the k-of-k robust label (protocols @1-@3); a sequential label ignores it
    robust_k: int
    #: the robust label's rule (qdgset.sim.label): the protocol's, with k = robust_k under k-of-k
    label_rule: RobustRule
    #: trials (nominal or re-trial) whose simulation went unstable since the engine was built;
    #: such a trial counts as failed at the stage where it happened
    unstable_rollouts: int

    def evaluate(self, poses: np.ndarray, *, seed: int = 0, dr_trials: int | None = None) -> TrialResults:
        """Every label of each pose: collision query, nominal trial, ``dr_trials`` re-trials per success."""
        ...

    def retrials(self, poses: np.ndarray, seed: int, ndr: int, first: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(n, ndr) bool held, (n,) steps: re-trials ``first .. first+ndr-1`` of poses that survived
        both shakes; each re-trial's noise depends only on (seed, pose, index), never on the batch."""
        ...

    def collides(self, poses: np.ndarray) -> np.ndarray:
        """(n,) bool: the open hand at the pose penetrates the object (the invalid label)."""
        ...

    def weights(self, poses: np.ndarray, mass_factor: np.ndarray | float = 1.0) -> np.ndarray | None:
        """(n,3) the object's weight (N) in the trial's world (gripper) frame; None without gravity."""
        ...


_lock = threading.Lock()
_installed = False
_seen: set[str] = set()
_unstable_messages = 0


def _on_mujoco_warning(message: str) -> None:
    global _unstable_messages
    if "simulation is unstable" in message:
        with _lock:
            _unstable_messages += 1
        return
    with _lock:
        new = message not in _seen
        _seen.add(message)
    if new:
        warnings.warn(f"MuJoCo: {message}", RuntimeWarning, stacklevel=2)


def route_mujoco_warnings() -> None:
    """Install qdgset's MuJoCo warning handler (idempotent; the handler is process-wide)."""
    global _installed
    if _installed:
        return
    import mujoco  # here, not at the top: PyBullet-only use of this module needs no MuJoCo

    mujoco.set_mju_user_warning(_on_mujoco_warning)
    _installed = True


def mujoco_warning_count() -> int:
    """MuJoCo "simulation is unstable" messages swallowed in this process so far (all engines)."""
    return _unstable_messages
