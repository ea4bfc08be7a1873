"""Each refusal docs/grippers.md lists ("A wrong spec ends in one line naming the field") that
test_spec.py and test_ros_models.py do not already make: a user's toy gripper (URDF + YAML, or the
toy linkage's ROS package) edited until the loader refuses it with that reason, in one line."""

from __future__ import annotations

import pytest

from qdgset.errors import ConfigError
from qdgset.grippers.load import load_gripper


def _refused(spec, message):
    with pytest.raises(ConfigError, match=message) as e:
        load_gripper(spec)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("edit, message", [
    # a link that is not in the model (the message lists those that are)
    (("palm: palm", "palm: hand"), r"field 'palm': no link 'hand' in toy.urdf \(links: palm, finger_a, finger_b\)"),
    # a pad centre outside the span from the palm to the fingertips
    (("close_speed: 0.1", "close_speed: 0.1\ntcp_z: 0.2"), r"the pad centre \(z 0.2000 m\) must lie between the palm top"),
    # pads with prismatic fingers
    (("close_speed: 0.1", "close_speed: 0.1\npads: [joint_a, joint_b]"), "field 'pads' is for parallel-linkage grippers"),
])
def test_spec_edits_are_refused(toy_spec, edit, message):
    toy_spec.write_text(toy_spec.read_text().replace(*edit))
    _refused(toy_spec, message)


@pytest.mark.parametrize("edit, message", [
    # both fingers open towards the same side: "inconsistent axes"
    (('<axis xyz="-1 0 0"/>', '<axis xyz="1 0 0"/>'), "inconsistent axes: both finger joints open towards the same side"),
    # fingers whose travels differ
    (('<limit lower="0" upper="0.03"', '<limit lower="0" upper="0.02"'), r"the finger joints' travels differ \(0.0200 and 0.0300 m\)"),
    # fingers that overlap when shut (joint_b's finger moved 8 mm into joint_a's)
    (('<origin xyz="0.005 0 0"/>', '<origin xyz="-0.003 0 0"/>'), "the fingers overlap by 8.0 mm when shut"),
    # a joint without limits: "zero opening"
    (('<limit lower="0" upper="0.03" effort="50" velocity="0.1"/>\n  </joint>\n  <joint name="joint_b"',
      '\n  </joint>\n  <joint name="joint_b"'), "zero opening: joint 'joint_a' has no travel"),
])
def test_model_edits_are_refused(toy_spec, edit, message):
    urdf = toy_spec.parent / "toy.urdf"
    text = urdf.read_text()
    assert edit[0] in text
    urdf.write_text(text.replace(*edit, 1))
    _refused(toy_spec, message)


@pytest.mark.parametrize("args, message", [
    # a pad joint not parallel to its crank (10° off)
    ("{pad_axis: '0 0.985 0.174'}", r"pad joint 'l_pad' is not parallel to crank 'l_crank' \(their axes, \[0.0, 0.985, "
                                    r"0.174\] and \[0.0, 1.0, 0.0\] in the grasp frame, are 10.0° apart\)"),
    # a pad link that turns while the crank moves (1.5° off: within the parallel test, but it turns)
    ("{pad_axis: '0 0.99966 0.02618'}", r"the pad link of 'l_pad' turns while 'l_crank' moves from 0 to 0.8 rad \(its points "
                                        r"move by up to \d\.\d\d mm about its centre\): not a parallel linkage"),
    # a crank not turning about y
    ("{crank_axis: '1 0 0'}", r"inconsistent axes: crank joint 'l_crank' turns about \[1.0, 0.0, 0.0\]"),
])
def test_linkages_the_engines_cannot_build_are_refused(toy_package, args, message):
    toy_package.write_text(toy_package.read_text() + f"args: {args}\n")
    _refused(toy_package, message)
