"""Hand grasp files in the report, ``show-grasp`` and the viewer: each grasp drawn as the hand's
collision geometry where its joints came to rest (``grasps/hand/grasp_qpos``, ``pregrasp_qpos``
where NaN), placed by ``T_object_G``; a hand whose YAML is gone drawn as grasp frames, said so,
never a crash; parallel-jaw drawings as before. The Allegro tests need the shared folder's hands
(skipped where absent)."""

from __future__ import annotations

import html
import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from qdgset.report import figures as F
from qdgset.report.build import build_report
from qdgset.report.data import load_object
from qdgset.report.glyph import hand_meshes, placed_segments
from qdgset.report.render import default_indices, render_grasps
from qdgset.report.shape import FALLBACK, FrameGlyph, GraspShapes

from ._synth import make_hand_dataset

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hands_helpers import hand_yaml  # noqa: E402


@pytest.fixture(scope="module")
def allegro(tmp_path_factory):
    from qdgset.grippers.hand import load_hand

    return load_hand(hand_yaml("allegro_right", tmp_path_factory.mktemp("allegro")))


@pytest.fixture(scope="module")
def hand_ds(allegro, tmp_path_factory):
    """A dataset of an Allegro object and one whose hand is nowhere to be found."""
    return make_hand_dataset(tmp_path_factory.mktemp("hands") / "ds", {"can_allegro": allegro, "can_ghost": None})


@pytest.fixture(scope="module")
def ghost_ds(tmp_path_factory):
    """A dataset of one hand object whose hand is nowhere to be found (needs no shared folder)."""
    return make_hand_dataset(tmp_path_factory.mktemp("ghost") / "ds", {"can_ghost": None})


def _expected_points(hand, g, row):
    """The hand's collision points in the object frame at the file's rest joints of ``row``."""
    q = g.hand["grasp_qpos"][row]
    q = np.where(np.isfinite(q), q, g.hand["pregrasp_qpos"][row])
    pts = np.concatenate(list(hand.geom_points(q).values()))
    T = g.transforms[row]
    return pts @ T[:3, :3].T + T[:3, 3]


def test_a_hand_grasp_is_its_collision_geometry_where_the_joints_came_to_rest(hand_ds, allegro):
    o = load_object(hand_ds, "can_allegro")
    g = o.grasps
    assert o.gripper.name == allegro.name and o.gripper_note is None and o.shapes.note is None
    for row in (0, 1, 5):  # rows 0 and 5 have no grasp_qpos: drawn at the pre-grasp
        shape = o.shapes.shape(row)
        q = g.hand["grasp_qpos"][row]
        q = np.where(np.isfinite(q), q, g.hand["pregrasp_qpos"][row])
        ref = np.concatenate(list(allegro.geom_points(q).values()))
        drawn = np.concatenate([p.vertices for p in shape.parts])
        np.testing.assert_allclose(drawn.min(0), ref.min(0), atol=1e-9)  # the hulls span the geometry
        np.testing.assert_allclose(drawn.max(0), ref.max(0), atol=1e-9)
        # every hull vertex is a collision point; the line drawing stays inside the hulls' box
        d = np.linalg.norm(drawn[:, None, :] - ref[None], axis=2).min(1)
        assert d.max() < 1e-9
        seg = shape.segments.reshape(-1, 3)
        assert (seg >= ref.min(0) - 1e-9).all() and (seg <= ref.max(0) + 1e-9).all()
        assert {p.name for p in shape.parts} == {"palm"} | {f.name for f in allegro.fingers}
    # the rest joints differ from the pre-grasp: the drawing moved with them
    assert not np.allclose(o.shapes.shape(1).segments, o.shapes.shape(0).segments)
    # placed by T_object_G, with one count per grasp (the viewer's colours follow them)
    rows = np.array([1, 2, 3])
    seg, per = o.shapes.placed_segments(rows)
    assert per.sum() == len(seg) and (per == len(o.shapes.shape(1).segments)).all()
    pts = _expected_points(allegro, g, 2)
    s2 = seg[per[0]:per[0] + per[1]].reshape(-1, 3)
    assert (s2.min(0) >= pts.min(0) - 1e-9).all() and (s2.max(0) <= pts.max(0) + 1e-9).all()
    assert o.shapes.tcp_z == pytest.approx(allegro.tcp_z)


def test_parallel_jaw_drawings_are_unchanged(synth_dataset):
    o = load_object(synth_dataset, "ycb_box")
    rows = np.arange(0, len(o.grasps), 7)
    seg, per = o.shapes.placed_segments(rows)
    np.testing.assert_array_equal(seg, placed_segments(o.grasps.transforms[rows], o.opening, o.gripper))
    assert (per == 4).all()
    parts = o.shapes.shape(rows[0]).parts
    for p, (v, f, name) in zip(parts, hand_meshes(o.opening, o.gripper), strict=True):
        np.testing.assert_array_equal(p.vertices, v)
        np.testing.assert_array_equal(p.faces, f)
        assert p.name == name and p.body == (name == "hand")


def test_the_hand_figure_draws_the_hand_at_its_grasps(hand_ds, allegro):
    o = load_object(hand_ds, "can_allegro")
    rows = default_indices(o, 2)
    T = o.grasps.transforms[rows]
    fig = F.grasps_on_object(o.name, o.vertices, o.faces, [o.shapes.shape(r) for r in rows], T, ["a", "b"])
    axes = [ax for ax in fig.axes]
    for k, row in enumerate(rows):
        ref = _expected_points(allegro, o.grasps, row)
        for c, (i, j) in enumerate(((0, 1), (0, 2), (1, 2))):
            ax = axes[3 * k + c]
            polys = [p.get_xy() for p in ax.patches if p.get_gid() == "grasp-part"]
            assert len(polys) == len(o.shapes.shape(row).parts)
            xy = np.concatenate(polys)
            np.testing.assert_allclose(xy.min(0), ref[:, [i, j]].min(0), atol=1e-9)
            np.testing.assert_allclose(xy.max(0), ref[:, [i, j]].max(0), atol=1e-9)


def test_a_hand_datasets_report_draws_the_hands_and_says_where_it_cannot(hand_ds, tmp_path):
    out = tmp_path / "report"
    page = build_report(hand_ds, out, max_archives=2)
    text = page.read_text(encoding="utf-8")
    summary = json.loads((out / "summary.json").read_text())
    assert (out / "hand_can_allegro.png").stat().st_size > 20000
    assert (out / "hand_can_ghost.png").is_file()  # drawn as grasp frames
    assert {"hand_can_allegro.png", "hand_can_ghost.png"} <= set(summary["figures"])
    assert '<h2 id="hands">Hands</h2>' in text and "allegro_right" in text
    ghost = [w for w in summary["warnings"] if w.startswith("can_ghost:")]
    assert len(ghost) == 1 and "ghost_hand not drawn" in ghost[0] and "/nonexistent/ghost_hand.yaml" in ghost[0]
    assert FALLBACK in ghost[0] and html.escape(FALLBACK) in text
    assert not [w for w in summary["warnings"] if w.startswith("can_allegro:")]
    # show-grasp on the file itself: the hand's links, shaded
    from qdgset.cli import main

    assert main(["show-grasp", str(hand_ds / "grasps" / "can_allegro.h5"), "--out", str(tmp_path / "a.png")]) == 0
    assert (tmp_path / "a.png").stat().st_size > 20000


def test_a_missing_hand_yaml_falls_back_to_grasp_frames(ghost_ds, tmp_path):
    o = load_object(ghost_ds, "can_ghost")
    assert isinstance(o.gripper, FrameGlyph) and o.gripper == FrameGlyph(0.12, 0.15)
    assert "ghost_hand not drawn" in o.gripper_note and "is not here" in o.gripper_note
    assert o.shapes.note == o.gripper_note and o.shapes.tcp_z == pytest.approx(0.075)
    seg, per = o.shapes.placed_segments([0, 3])
    assert (per == 3).all()
    T = o.grasps.transforms[3]
    np.testing.assert_allclose(seg[3], [T[:3, 3], T[:3, 3] + 0.15 * T[:3, 2]])  # approach, up to the reach
    fig = F.grasps_on_object(o.name, o.vertices, o.faces, [o.shapes.shape(0)], o.grasps.transforms[[0]], ["x"],
                             note=o.shapes.note)
    assert any(c.get_gid() == "grasp-segment" for c in fig.axes[0].collections)
    # show-grasp draws the frames too, and says why
    png = render_grasps(o, default_indices(o, 2), tmp_path / "ghost.png")
    assert png.stat().st_size > 10000
    # a recorded hand that is not JSON at all: frames of the default size, still no crash
    o.grasps.run["gripper_json"] = "{not json"
    shapes = GraspShapes.of(o.grasps)
    assert shapes.spec == FrameGlyph() and "not drawn" in shapes.note


def test_the_viewer_draws_hand_files(hand_ds, tmp_path):
    from qdgset.report.viewer import start_viewer

    v = start_viewer(hand_ds, "can_allegro", port=0, max_grasps=6, screenshot_dir=tmp_path)
    try:
        seg = np.asarray(v._lines.points)
        _s, per = v.obj.shapes.placed_segments(v.shown)
        assert len(seg) == per.sum() and per.min() > 100  # every link's hull edges, per grasp
        assert np.asarray(v._lines.colors).shape[0] == len(seg)
    finally:
        v.stop()

def test_the_viewer_draws_a_missing_hand_as_frames_and_says_so(ghost_ds, tmp_path):
    from qdgset.report.viewer import start_viewer

    v = start_viewer(ghost_ds, "can_ghost", port=0, max_grasps=6, screenshot_dir=tmp_path)
    try:
        assert len(np.asarray(v._lines.points)) == 3 * v.shown.size
        assert "ghost_hand not drawn" in v._status_text()
    finally:
        v.stop()


@pytest.mark.browser
@pytest.mark.timeout(180)
def test_the_viewer_draws_a_hand_in_a_real_browser(hand_ds, tmp_path):
    from qdgset.report.viewer import marker_colors, start_viewer

    from ._browser import Browser, find_chromium
    from .test_report_viewer import _load_rgb, _marker_pixels

    chromium = find_chromium()
    if chromium is None:
        pytest.skip("no chromium binary found (apt-get install chromium, or set QDGSET_CHROMIUM to its path)")
    n = 8
    v = start_viewer(hand_ds, "can_allegro", port=0, max_grasps=n, screenshot_dir=tmp_path)
    try:
        q = v.obj.grasps.quality[v.shown]
        colors = marker_colors(v.obj, v.shown)[np.isfinite(q)]
        with Browser(chromium) as b:
            t0 = time.monotonic()
            b.goto(v.url)
            client = v.wait_for_client(60)
            v.wait_until_ready(client, 30)
            v.set_markers_visible(False)
            bare = _load_rgb(v.screenshot(client, tmp_path / "hand_object_only.png", height=500, width=700))
            v.set_markers_visible(True)
            full = _load_rgb(v.screenshot(client, tmp_path / "hand_with_markers.png", height=500, width=700))
            elapsed = time.monotonic() - t0
    finally:
        v.stop()
    bare_px, _ = _marker_pixels(bare, colors)
    full_px, seen = _marker_pixels(full, colors)
    # a hand's outline is many times a parallel-jaw glyph: far more pixels per grasp
    assert full_px - bare_px > 200 * n, f"hands not drawn ({full_px} vs {bare_px} pixels)"
    assert seen >= 1
    assert elapsed < 120
