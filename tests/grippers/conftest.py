"""Fixtures for gripper tests: the Robotiq example specs read from the ROS package in the shared
folder (skipped where it is absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples" / "grippers"
#: The relative package path the example specs ship with (../shared beside the checkout).
SHIPPED_PACKAGE = "../../../shared/grippers/robotiq_description"


def robotiq_package() -> Path:
    """The ROS package in the shared folder (as tests/conftest.py finds that folder)."""
    return Path(os.environ.get("QDGSET_SHARED", ROOT.parent / "shared")) / "grippers" / "robotiq_description"


def robotiq_example(name: str, folder: Path) -> Path:
    """The example spec ``examples/grippers/NAME.yaml`` with its package folder pointed at the
    shared folder (``$QDGSET_SHARED`` may move it); skips where the package is absent."""
    pkg = robotiq_package()
    if not (pkg / "package.xml").is_file():
        pytest.skip(f"Robotiq ROS package not found at {pkg} (only in the project's shared/ folder)")
    text = (EXAMPLES / f"{name}.yaml").read_text()
    assert SHIPPED_PACKAGE in text
    folder.mkdir(parents=True, exist_ok=True)
    spec = folder / f"{name}.yaml"
    spec.write_text(text.replace(SHIPPED_PACKAGE, str(pkg)))
    return spec


@pytest.fixture(scope="session")
def robotiq_spec(tmp_path_factory):
    """``robotiq_spec("robotiq_2f_85")``: the path of that example spec, reading the shared package."""
    return lambda name: robotiq_example(name, tmp_path_factory.mktemp(name))


# ------------------------------------------------ a linkage gripper as a ROS package ships one
TOY_PACKAGE_XML = """<?xml version="1.0"?>
<package format="3"><name>toy_description</name><version>0.0.1</version>
<description>a toy linkage gripper</description><maintainer email="a@b.c">a</maintainer><license>BSD</license></package>
"""

# The left crank (50 mm, 0.3 rad past upright towards the centre when shut) turns about +y from shut
# (0) to open (0.8 rad); the right crank is a mimic (multiplier -1) with wider limits of its own, as
# in Robotiq's 2F-140; each pad joint mimics the left crank and counter-rotates, so the pads stay
# parallel. Visual meshes are DAE files that are missing or unreadable: they must never be read.
TOY_XACRO = """<?xml version="1.0"?>
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="toy_linkage">
  <xacro:arg name="right_z" default="0.05"/>
  <xacro:arg name="left_pad_multiplier" default="-1"/>
  <xacro:arg name="crank_axis" default="0 1 0"/>
  <xacro:arg name="pad_axis" default="0 1 0"/>
  <xacro:include filename="$(find toy_description)/urdf/links.xacro"/>
  <xacro:property name="L" value="0.05"/>
  <xacro:property name="a0" value="-0.3"/>
  <link name="base">
    <inertial><mass value="0.4"/><inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="package://toy_description/meshes/visual/base.dae"/></geometry></visual>
    <collision><origin xyz="0 0 0.02"/><geometry><box size="0.08 0.04 0.04"/></geometry></collision>
  </link>
  <xacro:crank name="l_crank_link" x="${L * sin(a0) / 2}" z="${L * cos(a0) / 2}" pitch="${a0}"/>
  <xacro:crank name="r_crank_link" x="${-L * sin(a0) / 2}" z="${L * cos(a0) / 2}" pitch="${-a0}"/>
  <xacro:pad name="l_pad_link" x="0.001"/>
  <xacro:pad name="r_pad_link" x="-0.001"/>
  <joint name="l_crank" type="revolute">
    <parent link="base"/><child link="l_crank_link"/><origin xyz="0.02 0 0.05"/>
    <axis xyz="$(arg crank_axis)"/><limit lower="0" upper="0.8" effort="10" velocity="1"/>
  </joint>
  <joint name="r_crank" type="revolute">
    <parent link="base"/><child link="r_crank_link"/><origin xyz="-0.02 0 $(arg right_z)"/>
    <axis xyz="$(arg crank_axis)"/><limit lower="-1.0" upper="1.0" effort="10" velocity="1"/>
    <mimic joint="l_crank" multiplier="-1"/>
  </joint>
  <joint name="l_pad" type="revolute">
    <parent link="l_crank_link"/><child link="l_pad_link"/><origin xyz="${L * sin(a0)} 0 ${L * cos(a0)}"/>
    <axis xyz="$(arg pad_axis)"/><limit lower="-0.8" upper="0" effort="10" velocity="1"/>
    <mimic joint="l_crank" multiplier="$(arg left_pad_multiplier)"/>
  </joint>
  <joint name="r_pad" type="revolute">
    <parent link="r_crank_link"/><child link="r_pad_link"/><origin xyz="${-L * sin(a0)} 0 ${L * cos(a0)}"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="0.8" effort="10" velocity="1"/>
    <mimic joint="l_crank" multiplier="1"/>
  </joint>
</robot>
"""

TOY_LINKS = """<?xml version="1.0"?>
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="crank" params="name x z pitch">
    <link name="${name}">
      <inertial><mass value="0.01"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
      <visual><geometry><mesh filename="package://toy_description/meshes/visual/crank.dae"/></geometry></visual>
      <collision><origin xyz="${x} 0 ${z}" rpy="0 ${pitch} 0"/><geometry><box size="0.006 0.01 0.05"/></geometry></collision>
    </link>
  </xacro:macro>
  <xacro:macro name="pad" params="name x">
    <link name="${name}">
      <inertial><mass value="0.02"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
      <visual><geometry><mesh filename="package://toy_description/meshes/visual/pad.dae"/></geometry></visual>
      <collision><origin xyz="${x} 0 0.02"/><geometry><mesh filename="package://toy_description/meshes/pad.stl"/></geometry></collision>
    </link>
  </xacro:macro>
</robot>
"""

TOY_SPEC = """name: toy_linkage
model: {model}
palm: base
fingers: [l_crank, r_crank]
pads: [l_pad, r_pad]
grasp_force: 20
close_speed: 0.1
"""


def write_toy_package(folder: Path, name: str = "toy_description") -> Path:
    """A ROS description package ``folder/name`` (package.xml, urdf/*.xacro, meshes/pad.stl, a
    garbage visual DAE) holding a toy linkage gripper; returns the package folder."""
    import trimesh

    pkg = folder / name
    (pkg / "urdf").mkdir(parents=True, exist_ok=True)
    (pkg / "meshes" / "visual").mkdir(parents=True, exist_ok=True)
    (pkg / "package.xml").write_text(TOY_PACKAGE_XML.replace("toy_description", name))
    (pkg / "urdf" / "toy.urdf.xacro").write_text(TOY_XACRO.replace("toy_description", name))
    (pkg / "urdf" / "links.xacro").write_text(TOY_LINKS.replace("toy_description", name))
    trimesh.creation.box(extents=[0.01, 0.02, 0.04]).export(pkg / "meshes" / "pad.stl")
    (pkg / "meshes" / "visual" / "pad.dae").write_text("<COLLADA>not really</COLLADA>")  # unreadable; crank.dae missing
    return pkg


@pytest.fixture
def toy_package(tmp_path) -> Path:
    """The toy linkage's ROS package and a spec beside it naming its xacro; returns the spec path."""
    pkg = write_toy_package(tmp_path / "src")
    spec = tmp_path / "toy_linkage.yaml"
    spec.write_text(TOY_SPEC.format(model=pkg.relative_to(tmp_path) / "urdf" / "toy.urdf.xacro"))
    return spec
