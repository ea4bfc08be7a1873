"""Shared helpers of the hand tests: the example hand YAMLs pointed at the shared folder (skipped where absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples" / "hands"
SHIPPED = "../../../shared/hands"
HANDS = {"allegro_right": "wonik_allegro", "leap_right": "leap_hand", "barrett_bh280": "barrett_hand_description"}


def hands_dir() -> Path:
    return Path(os.environ.get("QDGSET_SHARED", ROOT.parent / "shared")) / "hands"


def hand_yaml(name: str, folder: Path, **replace: str) -> Path:
    """``examples/hands/NAME.yaml`` with its paths pointed at the shared folder (skips where the hand is absent);
    ``replace`` swaps further text (old=new) to make bad variants."""
    d = hands_dir() / HANDS[name]
    if not d.is_dir():
        pytest.skip(f"hand {name} not found at {d} (only in the project's shared/ folder)")
    text = (EXAMPLES / f"{name}.yaml").read_text()
    assert SHIPPED in text
    text = text.replace(SHIPPED, str(hands_dir()))
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / f"{name}.yaml"
    p.write_text(text)
    return p


TOY_XML = """<mujoco model="toy_hand">
  <compiler angle="radian"/>
  <worldbody>
    <body name="palm">
      <geom type="box" size="0.04 0.04 0.01"/>
      <body name="thumb_base" pos="-0.03 0 0.01">
        <joint name="thumb_j" axis="0 1 0" range="-0.2 1.2"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.06" size="0.008" mass="0.02"/>
      </body>
      <body name="index_base" pos="0.03 0 0.01">
        <joint name="index_j" axis="0 1 0" range="-1.2 0.2"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.06" size="0.008" mass="0.02"/>
      </body>
    </body>
  </worldbody>
</mujoco>"""
TOY_YAML = """name: toy
model: toy.xml
palm: palm
frame: {origin: [0, 0, 0.01], approach: [0, 0, 1], closing: [1, 0, 0]}
effort: {"*": [0.5, "assumed"]}
thumb: thumb_base
synergies: {pinch: {thumb_j: [0, 1.0], index_j: [0, -1.0]}}
"""


def toy_hand(tmp_path: Path) -> Path:
    """A two-finger toy hand (thumb and index, one hinge each, one pinch synergy) that needs no shared files."""
    (tmp_path / "toy.xml").write_text(TOY_XML)
    (tmp_path / "toy.yaml").write_text(TOY_YAML)
    return tmp_path / "toy.yaml"
