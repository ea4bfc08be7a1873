"""``qdgset bench search --seeds``: a count or a list, and a clear error otherwise."""

import pytest

from qdgset.bench.search import _parse_seeds
from qdgset.errors import ConfigError


def test_seeds_count_and_list():
    assert _parse_seeds("3") == [0, 1, 2]
    assert _parse_seeds("0,") == [0]
    assert _parse_seeds("2,5") == [2, 5]


@pytest.mark.parametrize("text, words", [
    ("0", "a count must be at least 1"),  # was reported as "expected ... integers"
    ("x", "expected a count"),
    ("1,-2", "seeds ≥ 0"),
])
def test_seeds_errors_say_what_is_wrong(text, words):
    with pytest.raises(ConfigError, match=words):
        _parse_seeds(text)
