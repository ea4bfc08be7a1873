"""Grippers as ROS description packages ship them (docs/grippers.md, "Models from ROS description
packages"): xacro with ``$(find PKG)``, ``$(arg NAME)`` and ``package://`` meshes, visual meshes
never read, mimic joints whose own limits do not bound them; and both Robotiq grippers read from
their unmodified package (skipped where the shared folder lacks it)."""

from __future__ import annotations

import numpy as np
import pytest

from qdgset.cli import main
from qdgset.errors import ConfigError
from qdgset.grippers.load import load_gripper
from qdgset.grippers.spec import spec_from_json

from conftest import EXAMPLES, ROOT, SHIPPED_PACKAGE, TOY_SPEC, write_toy_package


# ------------------------------------------------------------------------ the toy ROS package
def test_xacro_package_loads_without_ros_and_without_visuals(toy_package):
    # $(find toy_description) and package://toy_description come from the package.xml above the
    # model; the visual DAE meshes (one missing, one unreadable) are never read.
    g = load_gripper(toy_package)
    assert g.linkage and g.crank == pytest.approx(0.05, abs=1e-9) and g.crank_angle == pytest.approx(-0.3, abs=1e-9)
    assert g.max_finger == pytest.approx(0.8) and g.pivot_x == pytest.approx(0.02) and g.pivot_z == pytest.approx(0.05)
    assert g.closed_gap == pytest.approx(0.0024, abs=1e-4)
    assert g.max_opening == pytest.approx(g.closed_gap + 2 * 0.05 * (np.sin(0.5) - np.sin(-0.3)), abs=1e-6)
    assert g.palm_z == pytest.approx(0.04, abs=1e-9)


def test_a_mimic_joints_own_limits_do_not_define_its_range(toy_package):
    # r_crank follows l_crank with multiplier -1 but has limits [-1, 1] of its own (as the 2F-140's
    # right knuckle does): its range is l_crank's mirrored, and the spec says so.
    g = load_gripper(toy_package)
    assert any("r_crank follows l_crank (multiplier -1, offset 0): its range [-0.8, 0]" in n and "[-1, 1]" in n
               for n in g.notes)
    assert spec_from_json(g.to_json()).notes == g.notes  # recorded with the spec a file carries


def test_limits_in_the_spec_replace_the_models(toy_package):
    toy_package.write_text(toy_package.read_text() + "limits: {l_crank: [0, 0.6]}\n")
    g = load_gripper(toy_package)
    assert g.max_finger == pytest.approx(0.6)  # the mimic follows the new range
    assert any("l_crank: range [0, 0.6] from the spec's limits (the model's: [0, 0.8])" in n for n in g.notes)
    assert any("its range [-0.6, 0]" in n for n in g.notes)


def test_packages_field_and_a_package_url_as_model(tmp_path):
    pkg = write_toy_package(tmp_path / "elsewhere" / "ws")
    spec = tmp_path / "spec" / "toy.yaml"
    spec.parent.mkdir()
    spec.write_text("packages: {toy_description: ../elsewhere/ws/toy_description}\n"
                    + TOY_SPEC.format(model="package://toy_description/urdf/toy.urdf.xacro"))
    g = load_gripper(spec)
    assert g.max_finger == pytest.approx(0.8) and g.source == "toy.urdf.xacro"
    assert (pkg / "package.xml").is_file()


def test_xacro_args_reach_the_model_and_a_refusal_names_what_differs(toy_package):
    # the right pivot 5 mm higher than the left: the refusal names the quantity, both joints and values
    toy_package.write_text(toy_package.read_text() + "args: {right_z: 0.055}\n")
    with pytest.raises(ConfigError, match=r"not mirror images about the approach axis: pivot height \(z\): 50\.0 mm "
                                          r"for 'l_crank' \(left\), 55\.0 mm for 'r_crank' \(right\)"):
        load_gripper(toy_package)


def test_a_pad_mimic_that_does_not_keep_the_pad_parallel_is_refused(toy_package):
    toy_package.write_text(toy_package.read_text() + "args: {left_pad_multiplier: 0.5}\n")
    with pytest.raises(ConfigError, match=r"pad joint 'l_pad' follows 'l_crank' \(multiplier 0.5, offset 0\): with crank "
                                          r"'l_crank' at 0.8 rad it is at 0.4 rad, where a pad that stays parallel is at -0.8 rad"):
        load_gripper(toy_package)


@pytest.mark.parametrize("edit, message", [
    # an unknown package in $(find ...) or package://, with the field that fixes it
    (("$(find toy_description)/urdf/links.xacro", "$(find other_pkg)/urdf/links.xacro"),
     r"\$\(find other_pkg\) in toy.urdf.xacro: package 'other_pkg' is not known: give its folder in field 'packages'"),
    (("package://toy_description/meshes/pad.stl", "package://other_pkg/meshes/pad.stl"),
     r"names package 'other_pkg', which is not known: give its folder in the spec's field 'packages'"),
    # xacro's own message for a file it cannot compile
    (('value="0.05"/>', 'value="${nothing_here}"/>'), r"xacro cannot compile toy.urdf.xacro \(.*nothing_here"),
    # a collision mesh that is not there (visual ones are never read)
    (("meshes/pad.stl", "meshes/gone.stl"), r"meshes/gone.stl.*not found"),
])
def test_broken_packages_are_one_line_errors(toy_package, edit, message):
    from qdgset.errors import MeshError

    for f in (toy_package.parent / "src" / "toy_description" / "urdf").iterdir():
        f.write_text(f.read_text().replace(*edit))
    with pytest.raises((ConfigError, MeshError), match=message) as e:
        load_gripper(toy_package)
    assert "\n" not in str(e.value)


def test_args_for_a_model_that_is_not_xacro_are_refused(toy_spec):
    toy_spec.write_text(toy_spec.read_text() + "args: {x: 1}\n")
    with pytest.raises(ConfigError, match="field 'args' gives xacro arguments, but the model toy.urdf is not a .xacro file"):
        load_gripper(toy_spec)


@pytest.mark.parametrize("limits, message", [
    ("{joint_z: [0, 1]}", r"field 'limits': 'joint_z' is not a finger joint \(fingers: joint_a, joint_b\)"),
    ("{joint_a: [0.03, 0]}", r"field 'limits': 'joint_a' must be \[lower, upper\] with lower < upper"),
    ("[0, 1]", r"field 'limits' must map finger joint names to \[lower, upper\]"),
])
def test_bad_limits_are_refused(toy_spec, limits, message):
    toy_spec.write_text(toy_spec.read_text() + f"limits: {limits}\n")
    with pytest.raises(ConfigError, match=message):
        load_gripper(toy_spec)


def test_an_unknown_package_folder_is_refused(toy_spec):
    toy_spec.write_text(toy_spec.read_text() + "packages: {toy_description: ../nowhere}\n")
    with pytest.raises(ConfigError, match="field 'packages': toy_description: folder .*nowhere not found"):
        load_gripper(toy_spec)


def test_a_urdf_with_its_own_mujoco_element_and_visuals_still_loads(toy_spec):
    # a URDF that already carries MuJoCo compiler settings, and visual meshes in a format nothing reads
    urdf = toy_spec.parent / "toy.urdf"
    text = urdf.read_text().replace("</robot>", '<mujoco><compiler angle="radian"/></mujoco></robot>')
    text = text.replace('<link name="palm">', '<link name="palm"><visual><geometry><mesh filename="meshes/palm.dae"/>'
                                              '</geometry></visual>')
    urdf.write_text(text)
    assert load_gripper(toy_spec).max_opening == pytest.approx(0.06, abs=1e-6)


# ---------------------------------------------------------- Robotiq, from the shared ROS package
@pytest.mark.parametrize("name, stroke", [("robotiq_2f_85", 0.085), ("robotiq_2f_140", 0.140)])
def test_robotiq_grippers_load_from_their_unmodified_package(robotiq_spec, name, stroke):
    g = load_gripper(robotiq_spec(name))
    assert g.linkage and abs(g.max_opening - stroke) < 1e-3  # the data sheet's stroke, within 1 mm
    assert g.closed_gap < 1e-3  # the pads meet when shut
    assert g.palm_z < g.pad_z_min < g.tcp_z < g.pad_z_max <= g.fingertip_z
    assert g.sources["stroke"].startswith(f"{round(stroke * 1000)} mm")
    assert any("adaptive (encompassing) mode" in n for n in g.notes)


def test_the_2f_85_reads_as_its_data_sheet(robotiq_spec):
    g = load_gripper(robotiq_spec("robotiq_2f_85"))
    assert g.max_opening == pytest.approx(0.085, abs=2e-4) and g.max_finger == pytest.approx(0.8)
    assert (g.pad_z_min, g.pad_z_max) == pytest.approx((0.1224, 0.1604), abs=5e-4)  # half open
    assert g.grasp_force == 235.0 and g.close_speed == 0.1
    # the hand's mass and the moving links add up to the data sheet's 0.925 kg
    assert g.hand_mass + 2 * (g.finger_mass + g.knuckle_mass) == pytest.approx(0.925, abs=2e-3)


def test_the_2f_140_mimic_and_its_stroke(robotiq_spec):
    g = load_gripper(robotiq_spec("robotiq_2f_140"))
    # the right knuckle mimics finger_joint (multiplier -1): its own limits (±0.725) are not its range
    assert any(n.startswith("right_outer_knuckle_joint follows finger_joint (multiplier -1, offset 0)") and "[-0.725, 0.725]" in n
               for n in g.notes)
    # the package's [0, 0.7] opens the pads to 128.7 mm; the example's limits reach the data sheet's 140 mm
    assert any("finger_joint: range [-0.078, 0.7] from the spec's limits (the model's: [0, 0.7])" in n for n in g.notes)
    assert g.opening_at(g.max_finger - 0.078) == pytest.approx(0.1287, abs=5e-4)
    assert g.hand_mass + 2 * (g.finger_mass + g.knuckle_mass) == pytest.approx(1.025, abs=2e-3)


def test_the_2f_140_without_the_limits_reads_the_packages_range(robotiq_spec, tmp_path):
    spec = robotiq_spec("robotiq_2f_140")
    alt = tmp_path / "as_shipped.yaml"
    alt.write_text("\n".join(ln for ln in spec.read_text().splitlines() if not ln.startswith("limits:")))
    g = load_gripper(alt)
    assert g.max_finger == pytest.approx(0.7) and g.max_opening == pytest.approx(0.1287, abs=5e-4)


def test_gripper_check_on_a_robotiq_says_what_is_simplified(robotiq_spec, tmp_path, capsys):
    out = tmp_path / "r85.png"
    assert main(["gripper", "check", str(robotiq_spec("robotiq_2f_85")), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "opening 85.0 mm" in text and "simplified: read as a parallel linkage" in text
    assert "note: underactuated" in text and out.stat().st_size > 10_000


def test_the_shipped_examples_find_the_package_beside_the_checkout():
    pkg = ROOT.parent / "shared" / "grippers" / "robotiq_description"
    if not (pkg / "package.xml").is_file():
        pytest.skip(f"Robotiq ROS package not found at {pkg} (only in the project's shared/ folder)")
    for name in ("robotiq_2f_85", "robotiq_2f_140"):
        f = EXAMPLES / f"{name}.yaml"
        assert SHIPPED_PACKAGE in f.read_text()
        assert load_gripper(f).name == name
