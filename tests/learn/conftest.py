"""The learning tests' small generated dataset, made once for both modules."""

from __future__ import annotations

from pathlib import Path

import pytest

from qdgset.pipeline.config import parse_config
from qdgset.pipeline.runner import generate


@pytest.fixture(scope="session")
def dataset(tmp_path_factory) -> Path:
    """Three built-in objects and one augmentation each, 200 fast-protocol trials per object."""
    out = tmp_path_factory.mktemp("learn") / "ds"
    # k of k with k = 1 (@3): enough robust labels in 200 trials to learn from
    cfg = parse_config({"budget": 200, "batch_size": 100, "dr_trials": 1, "protocol": "qdg-shake-fast@3",
                        "augmentation": {"count": 1},
                        "sources": [{"kind": "builtin", "options": {"names": ["cube_5cm", "cylinder_can", "box_small"]}}]})
    generate(cfg, out, workers=0, progress=False, quiet=True, report=False)
    return out
