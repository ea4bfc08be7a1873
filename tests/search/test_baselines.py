"""The baseline samplers of "A Billion Ways to Grasp" (qdgset.search.baselines)."""

from __future__ import annotations

import numpy as np
import pytest

from qdgset.grippers import panda
from qdgset.search.baselines import APPROACH_MAX_TILT, SAMPLERS, make_sampler, tilted_directions
from qdgset.grippers.spec import panda_spec
from qdgset.search.geometry import standoff_max

STANDOFF_MAX = standoff_max(panda_spec())


def test_tilted_directions_fill_the_cap_uniformly(rng):
    axis = np.tile([0.0, 0.0, 1.0], (20000, 1))
    d = tilted_directions(axis, np.pi / 4, rng)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    cos = d[:, 2]
    assert cos.min() >= np.cos(np.pi / 4) - 1e-12
    # uniform in solid angle: cos(tilt) is uniform on [cos 45°, 1]
    assert abs(np.mean(cos) - 0.5 * (1 + np.cos(np.pi / 4))) < 0.005
    assert abs(np.mean(d[:, 0])) < 0.01 and abs(np.mean(d[:, 1])) < 0.01


def test_approach_sampler_geometry(box_obj, rng):
    """Pad axis through a surface point, tilted at most 45° from the inward normal, palm 0–4.6 cm out."""
    sample = make_sampler("approach", box_obj, center=box_obj.center, side=0.3)
    poses, ok = sample(2000, rng)
    assert ok.all() and poses.shape == (2000, 4, 4)
    R, t = poses[:, :3, :3], poses[:, :3, 3]
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", R, R), np.tile(np.eye(3), (2000, 1, 1)), atol=1e-9)
    z = R[:, :, 2]
    # The point at gripper depth PALM_Z + d lies on the box surface, d in [0, STANDOFF_MAX].
    half = box_obj.extents / 2
    depths = np.linspace(panda.PALM_Z, panda.PALM_Z + STANDOFF_MAX, 200)
    pts = t[:, None, :] + depths[None, :, None] * z[:, None, :]
    on_surface = np.abs(np.abs(pts - box_obj.center) - half).min(axis=2) < 1e-3
    inside = np.all(np.abs(pts - box_obj.center) <= half + 1e-3, axis=2)
    assert np.mean(np.any(on_surface & inside, axis=1)) > 0.99
    # Tilt: the approach axis is within 45° of some inward face normal of the box.
    normals = np.concatenate([np.eye(3), -np.eye(3)])
    best = (z @ -normals.T).max(axis=1)
    assert best.min() >= np.cos(APPROACH_MAX_TILT) - 1e-6
    assert best.max() > 0.999 and np.mean(best < 0.9) > 0.2  # tilted, not only straight in


def test_every_sampler_is_a_method_and_deterministic(box_obj):
    from qdgset.search.methods import get_method

    for name in SAMPLERS:
        assert get_method(name).sampler == name
        s = make_sampler(name, box_obj, center=box_obj.center, side=0.3)
        a = s(50, np.random.default_rng(3))
        b = s(50, np.random.default_rng(3))
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])


def test_approach_sampler_finds_held_grasps(box_evaluator, rng):
    sample = make_sampler("approach", box_evaluator.obj, center=box_evaluator.obj.center, side=0.3)
    poses, _ = sample(150, rng)
    res = box_evaluator.evaluate(poses, seed=0, dr_trials=0)
    assert res.robust.sum() >= 5


def test_unknown_sampler_is_refused(box_obj):
    from qdgset.errors import ConfigError

    with pytest.raises(ConfigError):
        make_sampler("nosuch", box_obj, center=box_obj.center, side=0.3)
