"""Shared test fixtures: built-in objects, the YCB folder (skipped where absent), a private cache."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import trimesh

ROOT = Path(__file__).resolve().parents[1]


def shared_dir() -> Path:
    return Path(os.environ.get("QDGSET_SHARED", ROOT.parent / "shared"))


@pytest.fixture(scope="session", autouse=True)
def _private_cache(tmp_path_factory):
    """Keep decomposition caches of the test run away from the user's cache."""
    if "QDGSET_CACHE" not in os.environ:
        os.environ["QDGSET_CACHE"] = str(tmp_path_factory.mktemp("qdgset-cache"))
    yield


@pytest.fixture(scope="session")
def ycb_dir() -> Path:
    d = shared_dir() / "objects" / "ycb"
    if not (d / "objects.json").exists():
        pytest.skip(f"YCB reference objects not found at {d} (only in the project's shared/ folder)")
    return d


def box_mesh(extents) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=np.asarray(extents, dtype=float))
