from __future__ import annotations

import numpy as np
import pytest
import trimesh


@pytest.fixture(scope="session")
def box_obj():
    """A 4 x 6 x 10 cm box of 0.15 kg (convex: no decomposition; its narrow side fits the hand)."""
    from qdgset.objects.prepare import prepare_object

    return prepare_object(trimesh.creation.box(extents=[0.04, 0.06, 0.10]), mass=0.15, name="box4x6x10")


@pytest.fixture(scope="session")
def box_evaluator(box_obj):
    from qdgset.sim.trial import Evaluator

    # The 2 ms protocol: twice as fast, and nothing these tests check depends on the timestep. @3:
    # the k-of-k label these tests' accounting is written for (test_sequential.py: @4's label).
    return Evaluator(box_obj, "qdg-shake-fast@3", threads=1)


@pytest.fixture
def box_evaluator_seq(box_obj):
    """The same with the sequential robust label (qdg-shake-fast@4)."""
    from qdgset.sim.trial import Evaluator

    return Evaluator(box_obj, "qdg-shake-fast@4", threads=1)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
