from __future__ import annotations

import pytest

from ._helpers import make_grasps


@pytest.fixture
def grasps():
    return make_grasps()
