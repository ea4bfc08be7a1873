"""Grippers became data without moving a Panda label (docs/grippers.md).

The MuJoCo model text of a Panda scene is pinned to what the hand-written Panda model produced
before the refactor (sha256 of the whitespace-normalised MJCF, model name aside): the same model
text compiles to the same model, so every label, for every protocol, stays bit-identical. At the
refactor this was also checked directly: 144 arrays (labels of 200 poses on two objects under both
protocols and both engines, and the samples of nine search methods) compared bit for bit."""

from __future__ import annotations

import hashlib
import re

import numpy as np
import pytest
import trimesh

from qdgset.grippers.load import load_gripper
from qdgset.grippers.sampling import demo_poses
from qdgset.grippers.spec import panda_spec, spec_from_json
from qdgset.objects.prepare import prepare_object
from qdgset.sim.protocol import get_protocol
from qdgset.sim.scene import scene_xml
from qdgset.sim.trial import Evaluator

#: (protocol, sweep geoms) -> sha256[:16] of the pre-refactor Panda scene of a 5 cm, 0.1 kg box.
PINNED = {
    ("qdg-shake@1", False): "75d7b0e28a440da0",
    ("qdg-shake@1", True): "3ccda857743ffbe9",
    ("qdg-shake@2", False): "df58671b50d4e2a7",
    ("qdg-shake@2", True): "8d4f71d1f231b296",
}


@pytest.fixture(scope="module")
def box():
    return prepare_object(trimesh.creation.box(extents=[0.05, 0.05, 0.05]), mass=0.1, name="box")


@pytest.mark.parametrize("key", sorted(PINNED))
def test_panda_scene_is_the_pre_refactor_model(box, key):
    proto, sweep = key
    x = scene_xml(box, get_protocol(proto), sweep=sweep)
    x = re.sub(r'<mujoco model="[^"]*">', '<mujoco model="M">', x)
    x = re.sub(r"\s+", " ", x)
    assert hashlib.sha256(x.encode()).hexdigest()[:16] == PINNED[key]


def test_every_way_of_naming_the_panda_gives_the_same_bits(box):
    poses = demo_poses(box.mesh, 60, np.random.default_rng(4))
    ref = Evaluator(box).evaluate(poses, seed=1, dr_trials=2)
    again = spec_from_json(panda_spec().to_json())  # the spec as a grasp file records it
    for g in ("panda", panda_spec(), again):
        r = Evaluator(box, gripper=g).evaluate(poses, seed=1, dr_trials=2)
        for k in ("valid", "success", "fitness", "robust", "quality", "steps"):
            assert np.asarray(getattr(r, k)).tobytes() == np.asarray(getattr(ref, k)).tobytes(), k
    assert load_gripper("panda").digest == again.digest
