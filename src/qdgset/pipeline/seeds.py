"""Per-object seeds derived from the run's master seed and the object's name (never from order).

``object_seed(seed, name)`` feeds ``numpy.random.SeedSequence([seed, H(name)])`` with ``H`` the first
8 bytes of SHA-256 of the name, and returns a 31-bit integer: the same object gets the same seed
whatever else the dataset holds, in whatever order or on whatever worker it runs.
"""

from __future__ import annotations

import hashlib

import numpy as np


def name_key(name: str) -> int:
    return int.from_bytes(hashlib.sha256(str(name).encode("utf-8")).digest()[:8], "little")


def object_seed(seed: int, name: str) -> int:
    """A 31-bit seed for object ``name`` in a run with master seed ``seed``."""
    ss = np.random.SeedSequence([int(seed), name_key(name)])
    return int(ss.generate_state(1, dtype=np.uint32)[0] >> 1)
