"""GraspStream: a dataset read object by object or in fixed-size batches, with filters."""

from __future__ import annotations

import numpy as np
import pytest

from qdgset.dataset import GraspStream, load_dataset_arrays, load_dataset_grasps
from qdgset.dataset.errors import DatasetError

from ._helpers import make_dataset


@pytest.fixture
def ds(tmp_path):
    a = make_dataset(tmp_path / "ds", names=("o1", "o2", "o3", "o1_aug0"), seed=0)
    return a


def test_batches_are_the_flat_arrays_in_pieces(ds):
    flat = load_dataset_arrays(ds)
    stream = GraspStream(ds)
    assert len(stream) == 4 and stream.grasps == len(flat["transforms"])
    batches = list(stream.batches(7))
    assert [len(b) for b in batches[:-1]] == [7] * (len(batches) - 1) and 0 < len(batches[-1]) <= 7
    np.testing.assert_array_equal(np.concatenate([b.transforms for b in batches]), flat["transforms"])
    np.testing.assert_array_equal(np.concatenate([b.object_index for b in batches]), flat["object_index"])
    for key in ("robust", "quality", "dr_trials"):
        np.testing.assert_array_equal(np.concatenate([b.labels[key] for b in batches]), flat[key])
    b = next(b for b in batches if len(set(b.object_index)) == 2)  # a batch spanning two objects
    assert set(stream.mesh_files[b.object_index]) <= set(flat["mesh_files"])
    assert sum(len(b) for b in stream.batches(7, drop_last=True)) == 7 * (len(flat["transforms"]) // 7)


def test_filters_and_shuffle(ds):
    sets = load_dataset_grasps(ds)
    robust = list(GraspStream(ds, label="robust").objects())
    assert [o.name for o in robust] == list(sets)
    for o in robust:
        g = sets[o.name]
        np.testing.assert_array_equal(o.transforms, g.transforms[g.robust])
        assert o.labels["robust"].all() and o.mesh_file == g.mesh_path()
    q = np.concatenate([o.labels["quality"] for o in GraspStream(ds, min_quality=0.5).objects()])
    assert (q >= 0.5).all() and q.size == sum(int((np.nan_to_num(g.quality, nan=-1) >= 0.5).sum()) for g in sets.values())
    assert len(GraspStream(ds, kind="augmented")) == 1 and len(GraspStream(ds, names=["o2"])) == 1
    a = [(o.name, o.transforms) for o in GraspStream(ds).objects(seed=3)]
    b = [(o.name, o.transforms) for o in GraspStream(ds).objects(seed=3)]
    assert [n for n, _ in a] == [n for n, _ in b] and all(np.array_equal(x, y) for (_, x), (_, y) in zip(a, b))
    assert sorted(n for n, _ in a) == sorted(sets)  # every object once, each with all its rows
    assert sorted(map(len, (t for _, t in a))) == sorted(map(len, sets.values()))
    with pytest.raises(DatasetError, match="label must be one of"):
        GraspStream(ds, label="quality")


@pytest.mark.slow
def test_workers_read_the_same(ds):
    one = list(GraspStream(ds).batches(16, seed=1))
    two = list(GraspStream(ds, workers=2).batches(16, seed=1))
    assert len(one) == len(two)
    for x, y in zip(one, two):
        np.testing.assert_array_equal(x.transforms, y.transforms)
        np.testing.assert_array_equal(x.object_index, y.object_index)


def test_load_dataset_arrays_says_how_much_it_would_load(ds):
    n = len(load_dataset_arrays(ds)["transforms"])
    with pytest.raises(DatasetError, match=rf"would load {n} grasps of 4 objects .* above max_bytes=.*GraspStream"):
        load_dataset_arrays(ds, max_bytes=1000)
    assert len(load_dataset_arrays(ds, max_bytes=None)["transforms"]) == n
