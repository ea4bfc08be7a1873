"""qdgset.util: JSON-safe values and the cache folder."""

from __future__ import annotations

import json
import math

import numpy as np

from qdgset.util import cache_root, jsonable


def test_jsonable_turns_numpy_and_non_finite_values_into_json():
    v = {"a": np.float64("nan"), "b": np.arange(3), 1: b"xy", "c": (np.int32(4), math.inf), "d": np.bool_(True),
         "e": {"f": np.array([[1.5, np.nan]])}, "g": None, "h": "s"}
    out = jsonable(v)
    assert out == {"a": None, "b": [0, 1, 2], "1": "xy", "c": [4, None], "d": True, "e": {"f": [[1.5, None]]},
                   "g": None, "h": "s"}
    json.dumps(out, allow_nan=False)


def test_cache_root(monkeypatch, tmp_path):
    monkeypatch.setenv("QDGSET_CACHE", str(tmp_path))
    assert cache_root() == tmp_path
    monkeypatch.setenv("QDGSET_CACHE", "")
    assert cache_root().parts[-2:] == (".cache", "qdgset")
