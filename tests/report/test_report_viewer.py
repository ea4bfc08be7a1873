"""`qdgset view`: the viser server starts, serves its page and filters the grasps; with a real headless
Chromium, the object and the grasp markers are drawn and the screenshot button saves a PNG."""

from __future__ import annotations

import os
import shutil
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from qdgset.dataset.errors import DatasetError
from qdgset.errors import ConfigError
from qdgset.report.viewer import marker_colors, start_viewer

from ._browser import Browser, find_chromium


def test_viewer_serves_its_page_and_filters(synth_dataset, tmp_path):
    v = start_viewer(synth_dataset, "ycb_box", port=0, max_grasps=50, screenshot_dir=tmp_path)
    try:
        assert v.url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(v.url, timeout=10) as r:
            assert r.status == 200
            body = r.read()
        assert b"<html" in body.lower() or body[:2] == b"\x1f\x8b"
        g = v.obj.grasps
        assert v.shown.size == 50 and g.success[v.shown].all()
        rows = v.update(robust_only=True, max_grasps=10**6)
        assert np.array_equal(rows, np.flatnonzero(g.robust))
        rows = v.update(robust_only=False, min_quality=0.8)
        assert rows.size and (g.quality[rows] >= 0.8).all()
        rows = v.update(min_quality=0.0, include_failures=True)
        assert rows.size == len(g)
        c = marker_colors(v.obj, rows)
        assert c.dtype == np.uint8 and (c[~g.success] == 150).all()
        assert v.update(max_grasps=0).size == 0
        assert v.update(max_grasps=20).size == 20
        with pytest.raises(TypeError):
            v.update(colour="red")
    finally:
        v.stop()


def test_viewer_from_a_grasp_file_and_its_errors(synth_dataset, tmp_path):
    v = start_viewer(synth_dataset / "grasps" / "sn_mug.h5", port=0, robust_only=True)
    try:
        assert v.obj.name == "sn_mug" and v.obj.grasps.robust[v.shown].all()
    finally:
        v.stop()
    with pytest.raises(DatasetError, match="not in"):
        start_viewer(synth_dataset, "ycb_bx", port=0)
    with pytest.raises(DatasetError, match="name the OBJECT"):
        start_viewer(synth_dataset, port=0)
    with pytest.raises(ConfigError, match="min-quality"):
        start_viewer(synth_dataset, "ycb_box", port=0, min_quality=2.0)


# --------------------------------------------------------------------------------------------
# Real browser
# --------------------------------------------------------------------------------------------
def _load_rgb(path_or_bytes) -> np.ndarray:
    import io

    from PIL import Image

    src = io.BytesIO(path_or_bytes) if isinstance(path_or_bytes, bytes) else path_or_bytes
    return np.asarray(Image.open(src).convert("RGB"), dtype=float)


def _marker_pixels(img: np.ndarray, colors: np.ndarray) -> tuple[int, int]:
    """(pixels drawn in one of ``colors``, possibly blended with the white background by
    antialiasing; number of those colours seen on at least 10 pixels)."""
    white = np.array([255.0, 255.0, 255.0])
    p = img.reshape(-1, 3) - white
    hit = np.zeros(len(p), bool)
    seen = 0
    for c in np.unique(colors, axis=0).astype(float):
        d = c - white
        t = p @ d / (d @ d)
        resid = np.linalg.norm(p - t[:, None] * d, axis=1)
        m = (t > 0.4) & (t < 1.15) & (resid < 28)  # tolerates three.js tone mapping
        hit |= m
        seen += int(m.sum() >= 10)
    return int(hit.sum()), seen


def _object_pixels(img: np.ndarray) -> int:
    """Pixels of the (shaded, bluish-grey) object: not white, blue channel at least red, low saturation."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    mx, mn = img.max(-1), img.min(-1)
    return int(((mx < 245) & (b >= r - 4) & (b >= g - 4) & (mx - mn < 60) & (mx > 60)).sum())


@pytest.mark.browser
@pytest.mark.timeout(180)
def test_viewer_draws_object_and_markers_in_a_real_browser(synth_dataset, tmp_path):
    chromium = find_chromium()
    if chromium is None:
        pytest.skip("no chromium binary found (apt-get install chromium, or set QDGSET_CHROMIUM to its path)")
    n = 30
    shots = tmp_path / "shots"
    v = start_viewer(synth_dataset, "ycb_can", port=0, max_grasps=n, screenshot_dir=shots)
    try:
        assert v.shown.size == n
        q = v.obj.grasps.quality[v.shown]
        colors = marker_colors(v.obj, v.shown)[np.isfinite(q)]  # grey (unmeasured) looks like the object
        with Browser(chromium) as b:
            t0 = time.monotonic()
            b.goto(v.url)
            client = v.wait_for_client(60)  # connected: the scene nodes sent so far are replayed to it
            v.wait_until_ready(client, 30)  # ... and its camera reports the viewer's initial camera
            # a render taken through the browser reflects every scene update made before it
            v.set_markers_visible(False)
            # the environment map (image-based lighting) decodes asynchronously: until it is ready the
            # object renders dark, so render again until it is lit
            t_lit = time.monotonic() + 30
            while True:
                bare = _load_rgb(v.screenshot(client, tmp_path / "object_only.png", height=600, width=900))
                if _object_pixels(bare) > 0.01 * bare.shape[0] * bare.shape[1] or time.monotonic() > t_lit:
                    break
                time.sleep(0.5)
            v.set_markers_visible(True)
            full = _load_rgb(v.screenshot(client, tmp_path / "with_markers.png", height=600, width=900))
            page = b.screenshot()
            (tmp_path / "viewer_page.png").write_bytes(page)
            art = os.environ.get("QDGSET_TEST_ARTIFACTS")
            if art:
                Path(art).mkdir(parents=True, exist_ok=True)
                for f in ("viewer_page.png", "object_only.png", "with_markers.png"):
                    shutil.copy(tmp_path / f, Path(art) / f)
            # the screenshot button, clicked in the page, saves a PNG on the server side
            clicked = b.evaluate(
                "(() => { const b = [...document.querySelectorAll('button')]"
                ".find(e => e.textContent.trim() === 'Screenshot'); if (!b) return false; b.click(); return true; })()"
            )
            assert clicked, "no Screenshot button in the page"
            t_end = time.monotonic() + 30
            while time.monotonic() < t_end and not list(shots.glob("*.png")):
                time.sleep(0.2)
            saved = list(shots.glob("*.png"))
            urls = b.requested_urls()
            elapsed = time.monotonic() - t0
    finally:
        v.stop()

    # the object alone: bluish-grey pixels, no marker colours
    obj_px = _object_pixels(bare)
    assert obj_px > 0.01 * bare.shape[0] * bare.shape[1], f"object not drawn ({obj_px} pixels)"
    bare_markers, _ = _marker_pixels(bare, colors)
    full_markers, seen = _marker_pixels(full, colors)
    assert full_markers - bare_markers > 20 * n, f"markers not drawn ({full_markers} vs {bare_markers} pixels)"
    assert seen >= 0.3 * len(np.unique(colors, axis=0)), f"only {seen} marker colours visible"
    assert _object_pixels(full) > 0.3 * obj_px  # markers do not hide the object
    # the page as the user sees it: not blank, markers in the 3-D view (left of the control panel)
    page_img = _load_rgb(page)
    assert page_img.std() > 10
    view_part = page_img[:, : page_img.shape[1] - 360]
    assert _marker_pixels(view_part, colors)[0] > 10 * n and _object_pixels(view_part) > 1000
    # the button's PNG
    assert saved and _load_rgb(saved[0].read_bytes()).std() > 5
    # nothing fetched from elsewhere: only the viewer's own server (and inline data/blob URLs)
    foreign = [u for u in urls if not u.startswith((v.url, v.url.replace("http", "ws"), "data:", "blob:", "about:"))]
    assert not foreign, foreign
    assert elapsed < 120


def test_viewer_shows_a_rendered_camera_view(synth_dataset, tmp_path):
    """`qdgset view --camera-view V`: the view's point cloud (object frame) and camera are in the scene."""
    import shutil as _sh

    from qdgset.cli import main

    ds = tmp_path / "ds"
    _sh.copytree(synth_dataset, ds)
    assert main(["render", str(ds), "--views", "2", "--width", "80", "--height", "60"]) == 0
    v = start_viewer(ds, "ycb_box", port=0, camera_view=1)
    try:
        view = v._camera_view
        assert view is not None and view["points_object"].shape[1] == 3 and len(view["points_object"]) > 100
        T = view["T_object_camera"]
        assert np.allclose(view["points_object"], view["points_camera"] @ T[:3, :3].T + T[:3, 3])
    finally:
        v.stop()
    with pytest.raises(ConfigError, match="views 0 to 1"):
        start_viewer(ds, "ycb_box", port=0, camera_view=5)
    with pytest.raises(DatasetError, match="no views"):
        start_viewer(synth_dataset, "ycb_box", port=0, camera_view=0)
