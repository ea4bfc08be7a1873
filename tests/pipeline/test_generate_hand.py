"""``qdgset generate`` with a hand (docs/grippers.md, "Hands"): a config's ``gripper`` may be a hand
YAML; its objects run the hand trial (qdg-hand@2 for the default qdg-shake protocol) and their
files carry the hand block through subset, merge and every export; a hand job refuses
augmentations and a prior in one line; train and score refuse hands in one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from qdgset.errors import ConfigError
from qdgset.pipeline.config import load_config

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hands_helpers import hand_yaml, toy_hand  # noqa: E402

RUN = [sys.executable, "-m", "qdgset"]
def _config(tmp_path: Path, hand: Path, body: str = "[augmentation]\ncount = 0\n", budget: int = 60) -> Path:
    p = tmp_path / "job.toml"
    p.write_text(f'gripper = "{hand}"\nbudget = {budget}\nbatch_size = 30\n{body}\n'
                 '[[sources]]\nkind = "builtin"\noptions = { names = "sphere_6cm" }\n')
    return p


def test_a_hand_job_runs_the_hand_protocol(tmp_path):
    cfg = load_config(_config(tmp_path, toy_hand(tmp_path)))
    s = cfg.result_settings()
    assert s["protocol"] == "qdg-hand@2" and s["gripper"].startswith("toy@")


@pytest.mark.parametrize("body, says", [
    ("", "augmentations transfer parallel-jaw grasps only"),
    ('[augmentation]\ncount = 0\n', None),
])
def test_a_hand_job_needs_no_augmentations(tmp_path, body, says):
    path = _config(tmp_path, toy_hand(tmp_path), body=body)
    if says is None:
        load_config(path)
        return
    with pytest.raises(ConfigError, match=says):
        load_config(path)
    r = subprocess.run(RUN + ["generate", str(path), "--out", str(tmp_path / "ds")], capture_output=True, text=True)
    assert r.returncode == 2 and says in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "ds").exists()


def test_a_hand_protocol_with_a_parallel_jaw_gripper_is_refused(tmp_path):
    p = tmp_path / "job.toml"
    p.write_text('protocol = "qdg-hand@2"\n[[sources]]\nkind = "builtin"\noptions = { names = "sphere_6cm" }\n')
    with pytest.raises(ConfigError, match="is a hand protocol"):
        load_config(p)


@pytest.mark.slow
def test_generate_with_the_allegro_and_what_reads_its_files(tmp_path):
    hand = hand_yaml("allegro_right", tmp_path / "hand")
    cfg = _config(tmp_path, hand, budget=90)
    ds = tmp_path / "ds"
    r = subprocess.run(RUN + ["generate", str(cfg), "--out", str(ds), "--workers", "1", "--quiet"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    f = ds / "grasps" / "sphere_6cm.h5"
    with h5py.File(f) as h:
        n = len(h["grasps/transforms"])
        assert h["run"].attrs["protocol"] == "qdg-hand@2"
        assert h["gripper/type"][()].decode() == "allegro_right"
        assert h["grasps/hand/grasp_qpos"].shape == (n, 16) and len(h["hand/joint_names"]) == 16
        succ = h["grasps/qualities/qdgset/success"][()] == 1
        rest = h["grasps/hand/grasp_qpos"][()]
        assert succ.any() and np.isfinite(rest[succ]).all()  # every success's joints came to rest somewhere
    # a second run reuses the published file (nothing redone)
    r2 = subprocess.run(RUN + ["generate", str(cfg), "--out", str(ds), "--workers", "1", "--quiet"], capture_output=True, text=True)
    assert r2.returncode == 0 and h5py.File(f)["grasps/transforms"].shape[0] == n
    # subset and merge keep the hand block; every export carries it
    assert subprocess.run(RUN + ["subset", str(ds), "--out", str(tmp_path / "sub")], capture_output=True).returncode == 0
    assert subprocess.run(RUN + ["merge", str(ds), "--out", str(tmp_path / "mrg")], capture_output=True).returncode == 0
    for d in ("sub", "mrg"):
        with h5py.File(tmp_path / d / "grasps" / "sphere_6cm.h5") as h:
            assert h["grasps/hand/synergy"].shape == (n,)
    for fmt in ("acronym", "json", "zarr", "dexgraspbench"):
        r = subprocess.run(RUN + ["export", str(ds), "--format", fmt, "--out", str(tmp_path / f"x_{fmt}")], capture_output=True, text=True)
        if fmt == "zarr" and "zarr" in r.stderr and r.returncode != 0:
            continue  # the optional extra is absent
        assert r.returncode == 0, (fmt, r.stderr)
    with h5py.File(tmp_path / "x_acronym" / "grasps" / "sphere_6cm.h5") as h:
        assert h["grasps/hand/squeeze_qpos"].shape == (n, 16)
    doc = json.loads((tmp_path / "x_json" / "sphere_6cm.json").read_text())
    assert len(doc["hand"]["synergy"]) == n and doc["frames"].startswith("T_object_G")
    # the grasp model refuses hands in one line, writing nothing
    r = subprocess.run(RUN + ["train", str(ds), "--out", str(tmp_path / "m.qdgm")], capture_output=True, text=True)
    assert r.returncode == 2 and "parallel-jaw grasps only" in r.stderr and not (tmp_path / "m.qdgm").exists()
    np.save(tmp_path / "p.npy", np.tile(np.eye(4), (2, 1, 1)))
    r = subprocess.run(RUN + ["score", str(tmp_path / "m.qdgm"), str(f), str(tmp_path / "p.npy"), "--gripper", str(hand),
                              "--out", str(tmp_path / "s.npy")], capture_output=True, text=True)
    assert r.returncode == 2 and "is a hand" in r.stderr and not (tmp_path / "s.npy").exists()


def test_the_example_hand_job_parses():
    """examples/hands/generate_allegro_ycb.toml (the README's and docs/grippers.md's hand job)."""
    from hands_helpers import EXAMPLES, hands_dir

    if not (hands_dir() / "wonik_allegro").is_dir():
        pytest.skip("the Allegro is only in the project's shared/ folder")
    cfg = load_config(EXAMPLES / "generate_allegro_ycb.toml")
    assert cfg.result_settings()["protocol"] == "qdg-hand@2" and cfg.augmentations == 0
