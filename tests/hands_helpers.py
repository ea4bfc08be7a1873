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
