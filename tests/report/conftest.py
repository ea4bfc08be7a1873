"""Fixtures of the report tests: one synthetic dataset per session (no physics)."""

from __future__ import annotations

import pytest

from ._synth import make_synthetic_dataset


@pytest.fixture(scope="session")
def synth_dataset(tmp_path_factory):
    """A dataset with 2 sources, core and augmented objects, rescale factors, run logs, a failed
    and a pending object. Tests must not modify it (copy it first)."""
    return make_synthetic_dataset(tmp_path_factory.mktemp("report") / "ds")
