"""Hands as data (docs/grippers.md, "Hands"): the three shipped hands load as their publishers
ship them; bad YAMLs and models fail in one line (exit status 2 from the CLI), writing nothing."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from qdgset.grippers.hand import HandError, load_hand

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hands_helpers import hand_yaml  # noqa: E402

TOY = """<mujoco model="toy_hand">
  <compiler angle="radian"/>
  <worldbody>
    <body name="palm">
      <geom type="box" size="0.04 0.04 0.01"/>
      {fingers}
    </body>
  </worldbody>
</mujoco>"""
FINGER = """<body name="{n}_base" pos="{x} 0 0.01">
        <joint name="{n}_j" axis="0 1 0" range="{lo} {hi}"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.06" size="0.008" mass="0.02"/>
        <body name="{n}_tip" pos="0 0 0.06"><geom type="sphere" size="0.009" mass="0.005"/></body>
      </body>"""
TOY_YAML = """name: toy
model: toy.xml
palm: palm
frame: {{origin: [0, 0, 0.01], approach: [0, 0, 1], closing: [1, 0, 0]}}
effort: {{"*": [0.5, "assumed"]}}
{extra}
"""


def toy(tmp_path: Path, fingers=(("thumb", -0.03, -0.2, 1.2), ("index", 0.03, -1.2, 0.2)), extra: str = "thumb: thumb_base") -> Path:
    xml = TOY.format(fingers="".join(FINGER.format(n=n, x=x, lo=lo, hi=hi) for n, x, lo, hi in fingers))
    tmp_path.mkdir(parents=True, exist_ok=True)
    (tmp_path / "toy.xml").write_text(xml)
    p = tmp_path / "toy.yaml"
    p.write_text(TOY_YAML.format(extra=extra))
    return p


def test_toy_hand_derives_synergies(tmp_path):
    h = load_hand(toy(tmp_path))
    assert [f.name for f in h.fingers] == ["thumb_base", "index_base"]
    assert h.opposition == (("thumb_base", "index_base"),)
    (s,) = h.synergies
    assert s.derived and s.name == "pinch" and set(s.fingers) == {"thumb_base", "index_base"}
    # each finger closes towards the other: the thumb (at -x) to +1.2 rad about y, the index (at +x) to -1.2
    closed = dict(zip(s.joints, s.closed))
    assert closed["thumb_j"] == pytest.approx(1.2) and closed["index_j"] == pytest.approx(-1.2)
    assert h.mass == pytest.approx(h.model.body_mass.sum())


@pytest.mark.parametrize("extra, says", [
    ("thumb: thumb_base\nsynergies: {grip: {nope_j: [0, 1]}}", "no actuated joint 'nope_j'"),
    ("thumb: thumb_base\nsynergies: {grip: {}}", "has no joints"),
    ("thumb: thumb_base\njoints: [thumb_j, ghost]", "no joint 'ghost'"),
    ("thumb: pinky", "no finger 'pinky'"),
    ("thumb: thumb_base\npreshape: {index_j: 3}", "outside its range"),
    ("thumb: thumb_base\ncolour: red", "unknown hand field 'colour'"),
])
def test_bad_yaml_is_one_line(tmp_path, extra, says):
    with pytest.raises(HandError, match=says) as e:
        load_hand(toy(tmp_path, extra=extra))
    assert "\n" not in str(e.value)


def test_one_finger_hand_is_refused(tmp_path):
    with pytest.raises(HandError, match="at least two fingers"):
        load_hand(toy(tmp_path, fingers=(("index", 0.03, -1.2, 0.2),), extra=""))


def test_model_that_does_not_compile(tmp_path):
    p = toy(tmp_path)
    (tmp_path / "toy.xml").write_text("<mujoco><worldbody><body name='palm'><geom type='box' size='-1'/></body></worldbody>")
    with pytest.raises(HandError) as e:
        load_hand(p)
    assert "\n" not in str(e.value)


def test_cli_refuses_with_status_2_and_writes_nothing(tmp_path):
    p = toy(tmp_path, extra="synergies: {grip: {nope_j: [0, 1]}}")
    out = tmp_path / "hand.png"
    r = subprocess.run([sys.executable, "-m", "qdgset", "gripper", "check", str(p), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "nope_j" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_cli_check_draws_a_toy_hand(tmp_path):
    out = tmp_path / "hand.png"
    r = subprocess.run([sys.executable, "-m", "qdgset", "gripper", "check", str(toy(tmp_path)), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "synergy pinch (derived)" in r.stdout and "span" in r.stdout and out.stat().st_size > 1000


# ------------------------------------------------------------------ the shipped hands
def test_allegro_keeps_the_visual_mass(tmp_path):
    h = load_hand(hand_yaml("allegro_right", tmp_path))
    assert h.mass == pytest.approx(0.6445, abs=5e-4)  # the visual STLs' mass, kept
    assert h.model.ngeom == 21 and not any(h.model.geom_contype == 0)  # visual geoms dropped
    assert [s.name for s in h.synergies] == ["pinch", "pinch_middle", "tripod", "power"]
    assert h.thumb == "thumb" and len(h.joints) == 16 and np.all(h.effort == 0.7)


def test_leap_skips_its_missing_visual_meshes(tmp_path):
    h = load_hand(hand_yaml("leap_right", tmp_path))
    assert h.mass == pytest.approx(0.746, abs=1e-3)
    assert sum("missing: skipped" in n for n in h.notes) == 8
    assert len(h.fingers) == 4


def test_barrett_reads_the_xacro_with_stl_twins(tmp_path):
    h = load_hand(hand_yaml("barrett_bh280", tmp_path))
    assert h.joints == ("bh_j11_joint", "bh_j12_joint", "bh_j22_joint", "bh_j32_joint")
    assert h.thumb is None and len(h.opposition) == 3
    assert h.mass == pytest.approx(1.8)
    assert h.model.body_inertia[1:].max() < 0.01  # from the hulls, not the URDF's 1 and 0.01 kg·m²
    # the distal joints and the second spread joint follow (mimics)
    assert h.model.neq == 4


def test_barrett_without_the_mesh_map_names_the_dae(tmp_path):
    p = hand_yaml("barrett_bh280", tmp_path, **{"  meshes/palm_280.dae: meshes/stl/palm_280.stl\n": ""})
    with pytest.raises(Exception, match="palm_280.dae"):
        load_hand(p)


# ------------------------------------------------------------------ models as other publishers ship them
def test_palm_below_a_forearm_with_its_own_wrist_joint(tmp_path):
    """Shadow's MJCF: rh_forearm → rh_wrist (a joint) → rh_palm (its own wrist joint): the palm
    becomes the root at the origin, the forearm and wrist and both wrist joints go."""
    fingers = "".join(FINGER.format(n=n, x=x, lo=lo, hi=hi) for n, x, lo, hi in (("thumb", -0.03, -0.2, 1.2), ("index", 0.03, -1.2, 0.2)))
    xml = f"""<mujoco><compiler angle="radian"/><worldbody>
      <body name="forearm" pos="0.1 0.2 0.3" quat="0 1 0 1"><geom type="box" size="0.03 0.03 0.1" pos="0 0 -0.1"/>
        <body name="wrist" pos="0 0 0.2"><joint name="wrj2" axis="0 1 0" range="-0.5 0.2"/><geom type="sphere" size="0.01"/>
          <body name="palm" pos="0 0 0.03" quat="1 0 0 1"><joint name="wrj1" axis="1 0 0" range="-0.7 0.5"/>
            <geom type="box" size="0.04 0.04 0.01"/>{fingers}</body></body></body></worldbody>
      <equality><joint joint1="wrj1" joint2="wrj2"/></equality></mujoco>"""
    p = toy(tmp_path)
    (tmp_path / "toy.xml").write_text(xml)
    h = load_hand(p)
    assert h.joints == ("thumb_j", "index_j")
    assert h.model.body(1).name == "palm" and np.allclose(h.model.body_pos[1], 0) and np.allclose(h.model.body_quat[1], [1, 0, 0, 0])
    assert h.model.ngeom == 5 and h.model.nbody == 6  # the palm, two fingers of two bodies; no forearm or wrist
    assert any("forearm → wrist" in n for n in h.notes) and any("wrj1" in n for n in h.notes)
    assert h.model.neq == 0 and any("equality" in n and "dropped" in n for n in h.notes)  # it tied the wrist joints
    assert h.span == pytest.approx(load_hand(toy(tmp_path / "plain")).span)


def test_palm_inside_an_mjcf_frame_sits_at_the_origin(tmp_path):
    p = toy(tmp_path)
    xml = (tmp_path / "toy.xml").read_text().replace('<body name="palm">', '<frame pos="0.5 0 0" euler="0 1.2 0"><body name="palm" axisangle="1 0 0 0.4">')
    (tmp_path / "toy.xml").write_text(xml.replace("</worldbody>", "</frame></worldbody>"))
    import mujoco

    h = load_hand(p)
    d = mujoco.MjData(h.model)
    mujoco.mj_kinematics(h.model, d)
    assert np.allclose(d.xpos[1], 0) and np.allclose(d.xquat[1], [1, 0, 0, 0])
    assert h.span == pytest.approx(load_hand(toy(tmp_path / "plain")).span)


TWO_JOINT = """<body name="{n}_base" pos="{x} 0 0.01">
        <joint name="{n}_j" axis="0 1 0" range="{lo} {hi}"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.04" size="0.008" mass="0.02"/>
        <site name="{n}_s0" pos="0 0.01 0.01"/>
        <body name="{n}_tip" pos="0 0 0.04"><joint name="{n}_j2" axis="0 1 0" range="{lo} {hi}"/>
          <geom type="capsule" fromto="0 0 0 0 0 0.03" size="0.008" mass="0.005"/><site name="{n}_s1" pos="0 0.01 0.02"/></body>
      </body>"""


def tendon_toy(tmp_path: Path, extra: str) -> Path:
    """Shadow's coupling: each finger's two joints share one fixed tendon (the model's actuator
    drives the sum); and the Aero hand's: a spatial cable over sites, driven, and a spatial return spring."""
    p = toy(tmp_path, extra=extra)
    fingers = "".join(TWO_JOINT.format(n=n, x=x, lo=lo, hi=hi) for n, x, lo, hi in (("thumb", -0.03, -0.2, 1.2), ("index", 0.03, -1.2, 0.2)))
    tendons = "".join(f'<fixed name="{n}_t"><joint joint="{n}_j" coef="1"/><joint joint="{n}_j2" coef="1"/></fixed>' for n in ("thumb", "index"))
    tendons += ('<spatial name="index_cable"><site site="palm_s"/><site site="index_s0"/><site site="index_s1"/></spatial>'
                '<spatial name="index_spring" stiffness="100"><site site="index_s0"/><site site="index_s1"/></spatial>')
    acts = "".join(f'<position tendon="{n}" kp="10"/>' for n in ("thumb_t", "index_t", "index_cable"))
    xml = TOY.format(fingers=fingers).replace('<geom type="box" size="0.04 0.04 0.01"/>', '<geom type="box" size="0.04 0.04 0.01"/><site name="palm_s" pos="0.03 0.01 0.01"/>')
    (tmp_path / "toy.xml").write_text(xml.replace("</mujoco>", f"<tendon>{tendons}</tendon><actuator>{acts}</actuator></mujoco>"))
    return p


def test_tendon_coupled_joints_are_said_and_mimic_couples_them(tmp_path):
    h = load_hand(tendon_toy(tmp_path / "free", "thumb: thumb_base"))
    assert len(h.joints) == 4 and h.model.ntendon == 0
    assert sum("tendon" in n and "move independently" in n for n in h.notes) == 3
    assert any("index_cable (spatial: index_j, index_j2)" in n for n in h.notes)
    assert any("1 spring tendons dropped (index_spring)" in n for n in h.notes)
    h = load_hand(tendon_toy(tmp_path / "coupled", "thumb: thumb_base\nmimic: {thumb_j2: thumb_j, index_j2: [index_j, 0.5]}"))
    assert h.joints == ("thumb_j", "index_j") and h.model.neq == 2
    assert sum("field 'mimic' couples" in n for n in h.notes) == 3
    q = h.qpos(np.array([0.6, -0.8]))
    assert q[1] == pytest.approx(0.6) and q[3] == pytest.approx(-0.4)  # thumb_j2 = thumb_j, index_j2 = 0.5 · index_j
    assert [f.joints for f in h.fingers] == [("thumb_j",), ("index_j",)]


@pytest.mark.parametrize("mimic, says", [
    ("{ghost: index_j}", "no hinge or slide joint 'ghost'"),
    ("{index_j2: [index_j, x]}", "must be a number"),
    ("{index_j2: index_j2}", "already follows"),
    ("[index_j2]", "must map a joint"),
])
def test_bad_mimic_is_one_line(tmp_path, mimic, says):
    with pytest.raises(HandError, match=says) as e:
        load_hand(tendon_toy(tmp_path, f"thumb: thumb_base\nmimic: {mimic}"))
    assert "\n" not in str(e.value)


FLAT = """<body name="{n}_base" pos="{x} 0 0.01">
        <joint name="{n}_j" axis="0 1 0" range="{lo} {hi}"/>
        <geom type="capsule" fromto="0 0 0 {dx} 0 0" size="0.008" mass="0.02"/>
        <body name="{n}_tip" pos="{dx} 0 0"><geom type="sphere" size="0.009" mass="0.005"/></body>
      </body>"""


def flat_toy(tmp_path: Path, extra: str = "thumb: thumb_base") -> Path:
    """A flat hand (Shadow's and Allegro's fingers at their reference pose): both fingers lie in the
    palm's plane, pointing away from each other along ±x; lifting them (+z) closes the hand."""
    p = toy(tmp_path, extra=extra)
    fingers = FLAT.format(n="thumb", x=-0.04, dx=-0.06, lo=-0.2, hi=1.5) + FLAT.format(n="index", x=0.04, dx=0.06, lo=-1.5, hi=0.2)
    (tmp_path / "toy.xml").write_text(TOY.format(fingers=fingers))
    return p


def test_a_flat_hand_derives_synergies_that_lift_the_fingers(tmp_path):
    h = load_hand(flat_toy(tmp_path))
    (s,) = h.synergies
    closed = dict(zip(s.joints, s.closed))
    assert closed == {"thumb_j": pytest.approx(1.5), "index_j": pytest.approx(-1.5)}
    tips = h.fingertips(h.targets("pinch", 0.5))
    assert min(t[2] for t in tips.values()) > 0.04  # ahead of the palm face, nearer each other
    assert h.reach > 0.06


def test_span_counts_tips_ahead_of_the_palm_across_the_approach_axis(tmp_path):
    # upright fingers 60 mm apart, tips 69 mm ahead: the gap at the pre-shape
    assert load_hand(toy(tmp_path / "upright")).span == pytest.approx(0.060, abs=1e-3)
    # Allegro's pre-shape: the thumb upright (its tip 69 mm ahead), the index flat on the palm face.
    # 155 mm apart in space, but the index tip touches no object's side until it stands 10 mm
    # ahead: at t = 0.1 its tip is at x = 40 + 69·cos 8.6° = 108 mm and the thumb's (closing
    # too) at x = −30 + 69·sin 6.9° = −22 mm: 130 mm across the approach axis
    p = toy(tmp_path / "mixed")
    (tmp_path / "mixed" / "toy.xml").write_text(TOY.format(
        fingers=FINGER.format(n="thumb", x=-0.03, lo=-0.2, hi=1.2) + FLAT.format(n="index", x=0.04, dx=0.06, lo=-1.5, hi=0.2)))
    h = load_hand(p)
    tips = h.fingertips(h.preshape)
    assert np.linalg.norm(tips["thumb_base"] - tips["index_base"]) == pytest.approx(0.155, abs=1e-3)
    assert h.span == pytest.approx(0.130, abs=1e-3)
    ((syn, a, b, t, w),) = h.span_pairs()
    assert (syn, a, b, t, w) == ("pinch", "thumb_base", "index_base", pytest.approx(0.1), h.span)
    # fingers 20 mm apart that cross and part again (wider than at the pre-shape): counted until the tips meet
    h = load_hand(toy(tmp_path / "crossing", fingers=(("thumb", -0.01, -0.2, 1.5), ("index", 0.01, -1.5, 0.2)),
                      extra="thumb: thumb_base\nsynergies: {pinch: {thumb_j: 1.5, index_j: -1.5}}"))
    tips = h.fingertips(h.targets("pinch", 0.8))
    assert tips["thumb_base"][0] - tips["index_base"][0] > 0.05 and min(tips["thumb_base"][2], tips["index_base"][2]) > 0.01
    assert h.span == pytest.approx(0.020, abs=1e-3)


def test_approach_out_of_the_back_of_the_hand_is_refused(tmp_path):
    p = toy(tmp_path)
    p.write_text(p.read_text().replace("approach: [0, 0, 1]", "approach: [0, 0, -1]").replace("origin: [0, 0, 0.01]", "origin: [0, 0, -0.01]"))
    with pytest.raises(HandError, match="frame.approach must point out of the palm face"):
        load_hand(p)


def test_the_docs_yaml_names_every_hand_field():
    """docs/grippers.md "Hands": the reference YAML lists every field the loader knows, and no other."""
    import yaml

    from qdgset.grippers import hand

    text = (Path(__file__).resolve().parents[2] / "docs" / "grippers.md").read_text()
    block = text.split("### The YAML", 1)[1].split("```yaml", 1)[1].split("```", 1)[0]
    doc = yaml.safe_load(block)
    assert set(doc) == hand._KNOWN


def test_closing_gaps_say_when_fingertips_pass_each_other(tmp_path):
    # the toy's derived pinch: the tips come nearest at the end; 20 mm apart and closed to ±1.5 rad, they pass
    ((a, b, g0, gmin, tmin, g1),) = load_hand(toy(tmp_path / "meet")).closing_gaps("pinch")
    assert (a, b) == ("thumb_base", "index_base") and g0 == pytest.approx(0.06, abs=1e-3) and gmin < g0
    h = load_hand(toy(tmp_path / "crossing", fingers=(("thumb", -0.01, -0.2, 1.5), ("index", 0.01, -1.5, 0.2)),
                      extra="thumb: thumb_base\nsynergies: {pinch: {thumb_j: 1.5, index_j: -1.5}}"))
    ((a, b, g0, gmin, tmin, g1),) = h.closing_gaps("pinch")
    assert gmin < 0.01 and 0.05 < tmin < 0.2 and g1 > 0.05  # they meet at 0.069 m · sin θ = 0.01 m, θ = 0.145 rad
    r = subprocess.run([sys.executable, "-m", "qdgset", "gripper", "check", str(h.path), "--out", str(tmp_path / "c.png")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "the tips pass each other before the end" in r.stdout
