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


# ---------------------------------------------------------------- a user's gripper (URDF + YAML)
URDF = """<?xml version="1.0"?>
<robot name="toy">
  <link name="palm">
    <inertial><mass value="0.5"/><inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.02"/><geometry><box size="0.12 0.04 0.04"/></geometry></collision>
  </link>
  <link name="finger_a">
    <inertial><mass value="0.02"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.065"/><geometry><box size="0.01 0.02 0.05"/></geometry></collision>
  </link>
  <link name="finger_b">
    <inertial><mass value="0.02"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.065"/><geometry><box size="0.01 0.02 0.05"/></geometry></collision>
  </link>
  <joint name="joint_a" type="prismatic">
    <parent link="palm"/><child link="finger_a"/>
    <origin xyz="-0.005 0 0"/><axis xyz="{axis_a}"/><limit lower="0" upper="{travel}" effort="50" velocity="0.1"/>
  </joint>
  <joint name="joint_b" type="prismatic">
    <parent link="palm"/><child link="finger_b"/>
    <origin xyz="0.005 0 0"/><axis xyz="1 0 0"/><limit lower="0" upper="{travel}" effort="50" velocity="0.1"/>
  </joint>
</robot>
"""

YAML = """name: toy
type: toy_gripper
model: toy.urdf
palm: palm
fingers: [{finger_a}, joint_b]
frame:
  origin: [0, 0, 0]
  approach: [0, 0, 1]
  closing: {closing}
grasp_force: 60
close_speed: 0.1
"""


def write_toy(folder: Path, *, axis_a: str = "-1 0 0", travel: float = 0.03, finger_a: str = "joint_a",
              closing: str = "[1, 0, 0]") -> Path:
    """A box-shaped two-jaw gripper (60 mm opening, pads 50 mm tall at z 0.04–0.09) as URDF + YAML."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "toy.urdf").write_text(URDF.format(axis_a=axis_a, travel=travel))
    spec = folder / "toy.yaml"
    spec.write_text(YAML.format(finger_a=finger_a, closing=closing))
    return spec


@pytest.fixture
def toy_spec(tmp_path) -> Path:
    """A user's own gripper as URDF + YAML in a temporary folder (docs/grippers.md, "A spec file")."""
    return write_toy(tmp_path / "toy")


@pytest.fixture(scope="session")
def make_toy_gripper():
    """:func:`write_toy`, for tests that vary the toy gripper."""
    return write_toy
