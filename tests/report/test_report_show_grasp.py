"""`qdgset show-grasp` and the gripper glyph geometry (the gripper frame of docs/conventions.md)."""

from __future__ import annotations

import numpy as np
import pytest

from qdgset.cli import main
from qdgset.grippers import panda
from qdgset.report.data import load_object
from qdgset.report.glyph import glyph_segments, hand_meshes, placed_segments, quality_colors
from qdgset.report.render import default_indices, render_grasps


def _png_ok(path):
    from PIL import Image

    img = np.asarray(Image.open(path).convert("RGB"), dtype=float)
    assert path.stat().st_size > 10000 and img.std() > 10
    return img


def test_glyph_in_the_gripper_frame():
    seg = glyph_segments()
    assert seg.shape == (4, 2, 3)
    pts = seg.reshape(-1, 3)
    assert np.allclose(pts[:, 1], 0.0)
    assert pts[:, 2].min() == 0.0 and np.isclose(pts[:, 2].max(), panda.FINGERTIP_Z)
    assert np.isclose(np.abs(pts[:, 0]).max(), panda.MAX_OPENING / 2)
    assert np.allclose(seg[1, :, 2], panda.PALM_Z)  # palm bar along x
    assert np.allclose(seg[2, :, 0], 0.04) and np.allclose(seg[3, :, 0], -0.04)  # fingers at +-x
    # placed at a pose: the approach axis (+z of the gripper) maps to the pose's third column
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]  # gripper z -> object +x
    T[:3, 3] = [0.1, 0.2, 0.3]
    s = placed_segments(T[None])
    assert np.allclose(s[0, 1], [0.1 + panda.PALM_Z, 0.2, 0.3])
    assert np.allclose(s[2, 1], [0.1 + panda.FINGERTIP_Z, 0.2, 0.3 - 0.04])


def test_hand_hulls_open_to_the_opening():
    parts = {name: v for v, _f, name in hand_meshes(0.06)}
    assert parts["finger_left"][:, 0].min() == pytest.approx(0.03, abs=5e-4)
    assert parts["finger_right"][:, 0].max() == pytest.approx(-0.03, abs=5e-4)
    assert parts["finger_left"][:, 2].max() == pytest.approx(panda.FINGERTIP_Z, abs=1e-3)
    assert parts["hand"][:, 2].max() == pytest.approx(panda.PALM_Z, abs=1e-3)


def test_quality_colours():
    c = quality_colors(np.array([0.0, 1.0, np.nan]))
    assert c.shape == (3, 3) and np.allclose(c[2], 0.55) and not np.allclose(c[0], c[1])


def test_render_one_and_several_grasps(synth_dataset, tmp_path):
    g = load_object(synth_dataset, "ycb_box")
    best = default_indices(g, 3)
    assert g.grasps.labels["robust"][best[0]] == 1
    one = _png_ok(render_grasps(g, None, tmp_path / "one.png"))
    several = _png_ok(render_grasps(g, best, tmp_path / "three.png"))
    assert one.shape == several.shape


def test_cli_show_grasp(synth_dataset, tmp_path, capsys, monkeypatch):
    f = synth_dataset / "grasps" / "ycb_can.h5"
    out = tmp_path / "g.png"
    assert main(["show-grasp", str(f), "--index", "3", "-1", "--out", str(out)]) == 0
    _png_ok(out)
    assert capsys.readouterr().out.strip() == str(out)
    monkeypatch.chdir(tmp_path)
    assert main(["show-grasp", str(synth_dataset), "ycb_ball"]) == 0
    printed = capsys.readouterr().out.strip()
    assert printed.startswith(str(tmp_path / "ycb_ball_grasp")) and printed.endswith(".png")
    assert main(["show-grasp", str(f), "--index", "100000"]) == 2
    assert "out of range" in capsys.readouterr().err
    assert main(["show-grasp", str(synth_dataset), "no_such_object"]) == 2
    assert "not in" in capsys.readouterr().err
    assert main(["show-grasp", str(synth_dataset), "ycb_todo"]) == 2
    assert "no grasps yet" in capsys.readouterr().err
    assert main(["show-grasp", str(synth_dataset)]) == 2


def _overlaps(boxes) -> bool:
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            if boxes[i].overlaps(boxes[j]):
                return True
    return False


def test_tick_labels_do_not_overlap(synth_dataset):
    from qdgset.report.render import grasp_figure

    g = load_object(synth_dataset, "ycb_box")
    for idx in (None, default_indices(g, 3)):
        fig = grasp_figure(g, idx)
        renderer = fig.canvas.get_renderer()
        fig.draw(renderer)
        for ax in [a for a in fig.axes if a.name == "3d"]:
            for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
                boxes = [t.get_window_extent(renderer) for t in axis.get_ticklabels() if t.get_visible() and t.get_text()]
                assert 2 <= len(boxes) <= 4
                assert not _overlaps(boxes), [t.get_text() for t in axis.get_ticklabels()]


def test_best_k_are_distinct_grasps(synth_dataset):
    from qdgset.grippers.panda import TCP_Z
    from qdgset.report.render import DISTINCT_ANGLE_RAD, DISTINCT_PAD_M

    g = load_object(synth_dataset, "ycb_box")
    # make the best grasp appear three times (same pose, best labels): --best 3 must not pick the copies
    i0 = default_indices(g, 1)[0]
    gs = g.grasps
    T = gs.transforms.copy()
    lab = {k: v.copy() for k, v in gs.labels.items()}
    dup = [j for j in range(len(gs)) if j != i0][:2]
    for j in dup:
        T[j] = T[i0]
        for k in lab:
            lab[k][j] = lab[k][i0]
    gs.transforms[:] = T
    for k in lab:
        gs.labels[k][:] = lab[k]
    best = default_indices(g, 3)
    assert len(set(best)) == 3
    pads = T[best, :3, 3] + TCP_Z * T[best, :3, 2]
    for a in range(3):
        for b in range(a + 1, 3):
            far = np.linalg.norm(pads[a] - pads[b]) >= DISTINCT_PAD_M
            turned = np.arccos(np.clip(T[best[a], :3, 2] @ T[best[b], :3, 2], -1, 1)) >= DISTINCT_ANGLE_RAD
            assert far or turned
