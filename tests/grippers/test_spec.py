"""Gripper specs: the Panda's equals its constants, built-ins and a user's URDF + YAML load, and a
wrong spec is one clear error naming the field (docs/grippers.md)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from qdgset.errors import ConfigError
from qdgset.grippers import panda
from qdgset.grippers.load import load_gripper
from qdgset.grippers.spec import panda_spec


def test_panda_spec_is_the_panda_module():
    g = panda_spec()
    assert g.max_opening == panda.MAX_OPENING and g.tcp_z == panda.TCP_Z and g.palm_z == panda.PALM_Z
    assert g.fingertip_z == panda.FINGERTIP_Z and g.finger_joint_z == panda.FINGER_JOINT_Z
    assert g.geometry is panda.hand_geometry()
    assert load_gripper(None) is g and load_gripper("panda") is g and load_gripper("franka") is g


def test_wsg50_geometry_matches_its_data_sheet():
    g = load_gripper("wsg50")
    assert g.max_opening == pytest.approx(0.110, abs=1e-6)  # WSG 50-110: 110 mm stroke
    assert g.closed_gap == pytest.approx(0.0, abs=1e-6)
    assert g.palm_z == pytest.approx(0.0725, abs=1e-4)  # top of the 72.5 mm base
    assert g.pad_z_min < g.tcp_z < g.pad_z_max <= g.fingertip_z
    assert g.grasp_force == 80.0 and not g.force_from_protocol
    ext = g.geometry.hand.max(0) - g.geometry.hand.min(0)
    assert ext == pytest.approx([0.146, 0.050, 0.0725], abs=1e-4)
    doc = json.loads(g.to_json())
    assert doc["type"] == "wsg_50" and len(doc["hulls"]["hand"]) >= 8


def test_user_urdf_spec_is_understood(toy_spec):
    g = load_gripper(toy_spec)
    assert g.name == "toy" and g.acronym_type == "toy_gripper"
    assert g.max_opening == pytest.approx(0.06, abs=1e-6)
    assert g.palm_z == pytest.approx(0.04, abs=1e-6)
    assert (g.pad_z_min, g.pad_z_max) == pytest.approx((0.04, 0.09), abs=1e-6)
    assert g.tcp_z == pytest.approx(0.065, abs=1e-6)
    # The left finger (opening towards +x) is joint_b's, whatever order the spec lists them in.
    assert g.geometry.finger_left[:, 0].min() == pytest.approx(0.0, abs=1e-6)
    assert g.geometry.finger_right[:, 0].max() == pytest.approx(0.0, abs=1e-6)
    assert g.hand_mass == pytest.approx(0.5) and g.finger_mass == pytest.approx(0.02)


@pytest.mark.parametrize("kwargs, message", [
    ({"finger_a": "joint_x"}, "no joint 'joint_x'"),
    ({"travel": 0.0}, "zero opening"),
    ({"axis_a": "0 1 0"}, "inconsistent axes"),
    ({"closing": "[0, 1, 0]"}, "inconsistent axes"),
    ({"closing": "[0, 0.5, 1]"}, "inconsistent axes"),
])
def test_wrong_specs_are_refused_with_the_field(tmp_path, make_toy_gripper, kwargs, message):
    spec = make_toy_gripper(tmp_path / "bad", **kwargs)
    with pytest.raises(ConfigError, match=message):
        load_gripper(spec)


def test_missing_field_and_unknown_gripper(tmp_path, make_toy_gripper):
    spec = make_toy_gripper(tmp_path / "t")
    spec.write_text("\n".join(ln for ln in spec.read_text().splitlines() if not ln.startswith("grasp_force")))
    with pytest.raises(ConfigError, match="lacks field 'grasp_force'"):
        load_gripper(spec)
    with pytest.raises(ConfigError, match="unknown gripper 'robotiq'"):
        load_gripper("robotiq")
    with pytest.raises(ConfigError, match="not found"):
        load_gripper(tmp_path / "nothing.yaml")


def test_revolute_fingers_are_refused_with_the_reason(tmp_path, make_toy_gripper):
    spec = make_toy_gripper(tmp_path / "rev")
    urdf = spec.parent / "toy.urdf"
    urdf.write_text(urdf.read_text().replace('name="joint_a" type="prismatic"', 'name="joint_a" type="revolute"'))
    with pytest.raises(ConfigError, match="names the joints of the pad links in field 'pads'"):
        load_gripper(spec)
    spec.write_text(spec.read_text() + "pads: [joint_a, joint_b]\n")
    with pytest.raises(ConfigError, match="inconsistent axes: one finger joint is prismatic"):
        load_gripper(spec)


def test_xarm_linkage_moves_its_pads_on_an_arc():
    g = load_gripper("xarm")
    assert g.linkage and g.crank == pytest.approx(0.055, abs=1e-4)  # outer knuckle to finger joint
    assert g.max_opening == pytest.approx(0.0889, abs=5e-4)  # UFactory: 0-86 mm stroke
    # the pads stay parallel and move on a circle of the crank's radius about the pivot
    for q in np.linspace(0.0, g.max_finger, 5):
        left, right = g.fingers_at(q)
        assert np.allclose(left - left.mean(0), g.fingers_at(0.0)[0] - g.fingers_at(0.0)[0].mean(0))
        tip = np.array([g.pivot_x, 0.0, g.pivot_z]) + g.crank * np.array([np.sin(g.crank_angle + q), 0, np.cos(g.crank_angle + q)])
        assert np.linalg.norm(tip - np.array([g.pivot_x, 0, g.pivot_z])) == pytest.approx(g.crank)
        assert g.opening_at(q) == pytest.approx(left[:, 0].min() - right[:, 0].max(), abs=1e-9)
    assert g.finger_offset(g.max_finger)[2] < -0.005  # the pads drop over 5 mm opening out
    assert len(g.knuckles_at(0.3)) == 2


def test_grasp_pose_uses_the_grippers_tcp():
    g = load_gripper("wsg50")
    T = g.grasp_pose([0, 0, 0], [0, 0, -1], [1, 0, 0])
    # The pad centre (z = tcp_z in the gripper frame) lands on the requested point.
    assert np.allclose(T @ np.array([0, 0, g.tcp_z, 1.0]), [0, 0, 0, 1])


MJCF = """<mujoco model="toy_mjcf">
  <worldbody>
    <body name="palm">
      <geom type="box" size="0.06 0.02 0.02" pos="0 0 0.02" mass="0.5"/>
      <body name="finger_a" pos="-0.005 0 0">
        <joint name="joint_a" type="slide" axis="-1 0 0" range="0 0.03"/>
        <geom type="box" size="0.005 0.01 0.025" pos="0 0 0.065" mass="0.02"/>
      </body>
      <body name="finger_b" pos="0.005 0 0">
        <joint name="joint_b" type="slide" axis="1 0 0" range="0 0.03"/>
        <geom type="box" size="0.005 0.01 0.025" pos="0 0 0.065" mass="0.02"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_mjcf_spec_reads_like_the_urdf_one(tmp_path, toy_spec):
    (tmp_path / "toy.xml").write_text(MJCF)
    spec = tmp_path / "toy.yaml"
    spec.write_text(toy_spec.read_text().replace("model: toy.urdf", "model: toy.xml"))
    a, b = load_gripper(spec), load_gripper(toy_spec)
    for k in ("max_opening", "palm_z", "pad_z_min", "pad_z_max", "tcp_z", "fingertip_z", "hand_mass", "finger_mass"):
        assert getattr(a, k) == pytest.approx(getattr(b, k), abs=1e-9), k


FLIPPED = """<mujoco model="flip"><compiler angle="radian"/><worldbody><body name="palm">
  <geom type="box" size="0.05 0.02 0.01" pos="0 0 0.01" mass="0.5"/>
  
      <body name="l_crank" pos="0.02 0 0.08">
        <joint name="l_drive" type="hinge" axis="0 1 0" range="-0.8 0"/>
        <geom type="capsule" fromto="0 0 0 0.015465041154643925 0 -0.02570666260106842" size="0.003" mass="0.01"/>
        <body name="l_pad" pos="0.015465041154643925 0 -0.02570666260106842">
          <joint name="l_padj" type="hinge" axis="0 1 0"/>
          <geom type="box" size="0.004 0.01 0.02" pos="-0.004 0 0.03" mass="0.02"/>
        </body>
      </body>
      <body name="r_crank" pos="-0.02 0 0.08">
        <joint name="r_drive" type="hinge" axis="0 -1 0" range="-0.8 0"/>
        <geom type="capsule" fromto="0 0 0 -0.015465041154643925 0 -0.02570666260106842" size="0.003" mass="0.01"/>
        <body name="r_pad" pos="-0.015465041154643925 0 -0.02570666260106842">
          <joint name="r_padj" type="hinge" axis="0 -1 0"/>
          <geom type="box" size="0.004 0.01 0.02" pos="0.004 0 0.03" mass="0.02"/>
        </body>
      </body>
</body></worldbody></mujoco>
"""


def test_a_crank_hanging_below_its_pivot_is_refused(tmp_path):
    # a linkage the engines would build the wrong way round (its pads open by turning downwards)
    (tmp_path / "flip.xml").write_text(FLIPPED)
    spec = tmp_path / "flip.yaml"
    spec.write_text("name: flip\nmodel: flip.xml\npalm: palm\nfingers: [l_drive, r_drive]\npads: [l_padj, r_padj]\n"
                    "grasp_force: 20\nclose_speed: 0.1\n")
    with pytest.raises(ConfigError, match="cranks must point towards the fingertips"):
        load_gripper(spec)


@pytest.mark.parametrize("edit, message", [
    (("closing: [1, 0, 0]", "closng: [1, 0, 0]"), "unknown field 'frame.closng'"),
    (("name: toy", "name: panda"), "is a built-in gripper's name"),
    (("grasp_force: 60", "grasp_force: true"), "'grasp_force' must be a number"),
    (("name: toy", "name: [1, 2]"), "'name' must be a non-empty string"),
])
def test_spec_typos_are_refused(toy_spec, edit, message):
    toy_spec.write_text(toy_spec.read_text().replace(*edit))
    with pytest.raises(ConfigError, match=message):
        load_gripper(toy_spec)


def test_the_built_in_spec_files_ship_with_the_package():
    # a non-editable install carries only the package data pyproject.toml lists
    import fnmatch
    import tomllib
    from pathlib import Path

    from qdgset.grippers.load import DATA_DIR

    root = Path(__file__).resolve().parents[2]
    patterns = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["qdgset"]
    for f in DATA_DIR.iterdir():
        rel = f"grippers/data/{f.name}"
        assert any(fnmatch.fnmatch(rel, p) for p in patterns), f"{rel} is not in pyproject's package-data"


def test_advance_stops_the_open_fingers_just_before_contact():
    """The conservative advancement both engines use: it never passes the gap, and stops within 2·gap."""
    from qdgset.grippers.spec import panda_spec

    gs = panda_spec()
    wall = 0.012  # the object's face: a pad at finger position q lies q - wall from it
    seen = []

    def nearest(q):
        seen.append(q)
        return q - wall, None

    q = gs.advance(nearest, 0.001)
    assert seen[0] == gs.max_finger and all(x - wall >= 0.001 - 1e-12 for x in seen)
    assert 0.001 - 1e-12 <= q - wall <= 0.002
    assert gs.advance(lambda q: (None, None), 0.001) == gs.max_finger  # nothing near: stays open
