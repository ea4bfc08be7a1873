"""One way to build the MuJoCo trial engine of any gripper or hand (docs/grippers.md, "What the search
reads of a gripper"): a parallel-jaw :class:`~qdgset.grippers.spec.GripperSpec` gets an
:class:`~qdgset.sim.trial.Evaluator` under a ``qdg-shake`` protocol, a
:class:`~qdgset.grippers.hand.HandSpec` a :class:`~qdgset.sim.hand_trial.HandEvaluator` under a
``qdg-hand`` protocol. Both satisfy :class:`qdgset.sim.engine.TrialEngine`, so the search, the
pipeline, the files and the benches call :func:`make_engine` and never branch on the kind.

A ``qdg-shake`` protocol name given with a hand (the commands' default) means the default hand
protocol (``qdg-hand@2``: the trial of a hand with ``qdg-shake@4``'s label); a ``qdg-hand`` name given
with a parallel-jaw gripper is an error.
"""

from __future__ import annotations

import os
from typing import Any

from qdgset.errors import ConfigError
from qdgset.grippers.hand import is_hand_file, load_any_gripper
from qdgset.sim.hand_trial import HandEvaluator, HandProtocol, get_hand_protocol, hand_protocol_for
from qdgset.sim.protocol import DEFAULT_PROTOCOL, get_protocol, with_label
from qdgset.sim.trial import Evaluator


def is_hand(gripper: Any) -> bool:
    """True for a multi-finger hand (a spec with hand genes: a synergy, perhaps a spread)."""
    return bool(getattr(gripper, "hand_genes", ()))


def names_hand(gripper: Any) -> bool:
    """True when ``gripper`` (a spec, or how a config names one: a built-in name, a spec or hand
    YAML's path) is a hand; a YAML is only read, not loaded."""
    if isinstance(gripper, (str, os.PathLike)):
        return is_hand_file(gripper)
    return is_hand(gripper)


def _protocol_for(protocol: Any, hand: bool, p0: float | None = None, confidence: float | None = None,
                  who: str = "the gripper"):
    """The protocol a hand's (``hand``) or a parallel-jaw gripper's engine runs for ``protocol``."""
    name = DEFAULT_PROTOCOL if protocol is None else protocol
    if hand:
        return hand_protocol_for(name, p0, confidence)
    if isinstance(protocol, HandProtocol) or str(protocol).startswith("qdg-hand"):
        raise ConfigError(f"protocol {getattr(protocol, 'id', protocol)} is a hand protocol: {who} is a "
                          "parallel-jaw gripper (use a qdg-shake protocol)")
    return with_label(name, p0, confidence)


def engine_protocol_id(protocol: Any, gripper: Any = None) -> str:
    """``NAME@VERSION`` of the protocol the engine of ``gripper`` runs for ``protocol`` (what a
    grasp file's ``run/protocol`` then says), without loading the gripper or compiling anything."""
    return _protocol_for(protocol, names_hand(gripper)).id


def lookup_protocol(name: str):
    """The registered protocol ``name`` (``NAME@VERSION`` or a bare name), a hand's or a gripper's."""
    return get_hand_protocol(name) if str(name).startswith("qdg-hand") else get_protocol(name)


def recorded_protocol(name: str, settings: Any = None):
    """The protocol a grasp file recorded: its settings (``run/protocol_settings``, JSON) read as
    the kind of protocol ``name`` (``run/protocol``) is, or the registered ``name`` without them."""
    registered = lookup_protocol(name)
    return type(registered).from_json(settings) if isinstance(settings, str) and settings.startswith("{") else registered


def engine_protocol(protocol: Any, gripper: Any = None, p0: float | None = None, confidence: float | None = None):
    """The protocol object the engine of ``gripper`` (a spec, a built-in name, a spec or hand YAML;
    None = the Panda) runs for the name ``protocol`` (None = the default), with ``p0``/``confidence``
    applied to a sequential robust label."""
    g = load_any_gripper(gripper)
    return _protocol_for(protocol, is_hand(g), p0, confidence, f"gripper {g.name}")


def make_engine(obj, gripper: Any = None, protocol: Any = None, *, threads: int = 1, robust_k: int = 3,
                p0: float | None = None, confidence: float | None = None):
    """The MuJoCo trial engine of ``gripper`` on the prepared object ``obj`` (compiled once; see the
    module docstring for how ``protocol`` is read)."""
    g = load_any_gripper(gripper)
    proto = engine_protocol(protocol, g, p0, confidence)
    if is_hand(g):
        return HandEvaluator(obj, g, proto, threads=threads, robust_k=robust_k)
    return Evaluator(obj, proto, threads=threads, robust_k=robust_k, gripper=g)
