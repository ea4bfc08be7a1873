"""``qdgset view DATASET OBJECT``: an interactive 3-D page of an object and its grasps (viser).

The object mesh and one line drawing per grasp coloured by quality: a parallel-jaw gripper's glyph
(stem, palm bar, fingers; :mod:`qdgset.report.glyph`), a hand's link hulls as edges at the joints
where the grasp came to rest (:mod:`qdgset.report.shape`), or, for a hand whose YAML is not found
here, the grasp frame (the panel says so). Filters (robust only, minimum quality, maximum count,
failures) and a screenshot button that asks the browser for a render of the current view and
saves it as a PNG on the server side (and offers it to the browser as a download). viser serves
its own web client from the pip package: no CDN, nothing fetched from elsewhere.
"""

from __future__ import annotations

import io
import math
import os
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from qdgset.dataset.views import find_views, read_views, view_sample
from qdgset.errors import ConfigError, QdgsetError
from qdgset.grippers.hand import load_any_gripper
from qdgset.report.data import ObjectGrasps, load_object
from qdgset.report.glyph import colormap, quality_colors

OBJECT_COLOR = (176, 186, 204)
FAILURE_COLOR = (150, 150, 150)
DEFAULT_MAX = 500
MARKER_PX = 3.0


@dataclass
class Filters:
    robust_only: bool = False
    min_quality: float = 0.0
    max_grasps: int = DEFAULT_MAX
    include_failures: bool = False


def select(g: ObjectGrasps, f: Filters, order: np.ndarray | None = None) -> np.ndarray:
    """Row indices shown under ``f``: successes (and failures if asked), robust only, quality ≥
    ``min_quality`` (an unmeasured quality passes only when the threshold is 0), at most
    ``max_grasps`` taken in ``order`` (a fixed shuffle, so that a subsample covers the object)."""
    lab = g.grasps.labels
    n = len(g.grasps)
    keep = np.ones(n, bool) if f.include_failures else lab["success"].astype(bool)
    if f.robust_only:
        keep &= lab["robust"].astype(bool)
    q = lab["quality"].astype(float)
    if f.min_quality > 0:
        keep &= np.isfinite(q) & (q >= f.min_quality)
    order = np.arange(n) if order is None else order
    rows = order[keep[order]]
    return np.sort(rows[: max(0, int(f.max_grasps))])


def marker_colors(g: ObjectGrasps, rows: np.ndarray) -> np.ndarray:
    """uint8 RGB per shown grasp: quality colour for successes, grey for failures."""
    q = g.grasps.labels["quality"][rows].astype(float)
    rgb = np.round(quality_colors(q) * 255).astype(np.uint8)
    fail = ~g.grasps.labels["success"][rows].astype(bool)
    rgb[fail] = FAILURE_COLOR
    return rgb


def srgb_to_linear_u8(rgb: np.ndarray) -> np.ndarray:
    """sRGB colours (uint8) encoded as linear values (uint8).

    viser hands line vertex colours to three.js as linear values, and the renderer encodes its
    output as sRGB: without this the markers come out paler than the colour bar says.
    """
    c = np.asarray(rgb, float) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return np.round(lin * 255.0).astype(np.uint8)


def _gradient_html() -> str:
    cm = colormap()
    stops = ", ".join(
        "#%02x%02x%02x %d%%" % (*(int(round(255 * c)) for c in cm(t)[:3]), int(100 * t))
        for t in np.linspace(0, 1, 6)
    )
    return (
        '<div style="font-size:12px;margin:2px 0 6px 0">grasp quality (DR success fraction)'
        f'<div style="height:10px;border-radius:3px;background:linear-gradient(to right, {stops})"></div>'
        '<div style="display:flex;justify-content:space-between"><span>0</span><span>0.5</span><span>1</span></div>'
        '<div>grey: quality not measured / failure</div></div>'
    )


@dataclass
class Viewer:
    """A running viewer (see :func:`start_viewer`)."""

    server: Any
    url: str
    obj: ObjectGrasps
    filters: Filters
    screenshot_dir: Path
    shown: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    screenshots: list[Path] = field(default_factory=list)
    _lock: threading.RLock = field(default_factory=threading.RLock, repr=False)
    _order: np.ndarray | None = field(default=None, repr=False)
    _lines: Any = field(default=None, repr=False)
    _gui: dict[str, Any] = field(default_factory=dict, repr=False)
    _markers_visible: bool = field(default=True, repr=False)
    _camera_position: np.ndarray | None = field(default=None, repr=False)

    # --- scene ----------------------------------------------------------------------------
    def update(self, **changes: Any) -> np.ndarray:
        """Apply filter changes (``robust_only``, ``min_quality``, ``max_grasps``,
        ``include_failures``), redraw the markers and return the rows shown."""
        with self._lock:
            for k, v in changes.items():
                if not hasattr(self.filters, k):
                    raise TypeError(f"unknown filter {k!r}")
                setattr(self.filters, k, v)
            rows = select(self.obj, self.filters, self._order)
            self.shown = rows
            if self._lines is not None:
                self._lines.remove()
                self._lines = None
            if rows.size:
                seg, per_grasp = self.obj.shapes.placed_segments(rows)
                rgb = np.repeat(srgb_to_linear_u8(marker_colors(self.obj, rows)), per_grasp, axis=0)
                colors = np.repeat(rgb[:, None, :], 2, axis=1)
                self._lines = self.server.scene.add_line_segments(
                    "/grasps", seg.astype(np.float32), colors, thickness=MARKER_PX, thickness_units="screen",
                    visible=self._markers_visible)
            status = self._gui.get("status")
            if status is not None:
                status.content = self._status_text()
            return rows

    def set_markers_visible(self, visible: bool) -> None:
        with self._lock:
            self._markers_visible = bool(visible)
            if self._lines is not None:
                self._lines.visible = bool(visible)

    def _status_text(self) -> str:
        c = self.obj.grasps.counts()
        note = self.obj.shapes.note
        return (f"**{self.obj.name}**: {c['grasps']} grasps, {c['successes']} successful, {c['robust']} robust. "
                f"Showing **{self.shown.size}**." + (f"\n\n*{note}.*" if note else ""))

    # --- clients ----------------------------------------------------------------------------
    def wait_for_client(self, timeout: float = 30.0) -> Any:
        """The first connected browser client (waits up to ``timeout`` s; TimeoutError)."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            clients = self.server.get_clients()
            if clients:
                return next(iter(clients.values()))
            time.sleep(0.05)
        raise TimeoutError(f"no browser connected to {self.url} within {timeout:.0f} s")

    def wait_until_ready(self, client: Any = None, timeout: float = 30.0) -> Any:
        """Wait until a browser shows the scene from the viewer's initial camera (its camera reports
        arrive after the scene replay); returns the client."""
        client = client or self.wait_for_client(timeout)
        t_end = time.monotonic() + timeout
        target = np.asarray(self._camera_position, float)
        tol = 1e-3 * max(1.0, float(np.linalg.norm(target)))
        while time.monotonic() < t_end:
            try:
                pos = np.asarray(client.camera.position, float)
            except Exception:  # noqa: BLE001 - no camera report yet
                pos = None
            if pos is not None and np.allclose(pos, target, atol=tol):
                return client
            time.sleep(0.05)
        raise TimeoutError(f"the browser at {self.url} did not take the initial camera within {timeout:.0f} s")

    def screenshot(self, client: Any = None, path: str | os.PathLike | None = None, *,
                   height: int | None = None, width: int | None = None, timeout: float = 30.0,
                   download: bool = False) -> Path:
        """Ask a browser for a render of its current view and save it as an opaque PNG."""
        from PIL import Image

        client = client or self.wait_for_client(timeout)
        h = int(height or getattr(client.camera, "image_height", 0) or 720)
        w = int(width or getattr(client.camera, "image_width", 0) or 1280)
        img = np.asarray(client.get_render(h, w, transport_format="png", timeout=timeout))
        if img.ndim == 3 and img.shape[2] == 4:  # transparent background -> white
            a = img[..., 3:4].astype(float) / 255.0
            img = np.round(img[..., :3] * a + 255.0 * (1.0 - a)).astype(np.uint8)
        if path is None:
            self.screenshot_dir.mkdir(parents=True, exist_ok=True)
            stamp = datetime.now().strftime("%Y%m%d-%H%M%S-%f")[:-3]
            path = self.screenshot_dir / f"qdgset_view_{self.obj.name}_{stamp}.png"
        path = Path(path)
        buf = io.BytesIO()
        Image.fromarray(img[..., :3]).save(buf, format="PNG")
        path.write_bytes(buf.getvalue())
        self.screenshots.append(path)
        if download:
            client.send_file_download(path.name, buf.getvalue())
        return path

    def stop(self) -> None:
        self.server.stop()


def start_viewer(
    target: str | os.PathLike,
    name: str | None = None,
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    max_grasps: int = DEFAULT_MAX,
    robust_only: bool = False,
    min_quality: float | None = None,
    include_failures: bool = False,
    screenshot_dir: str | os.PathLike | None = None,
    verbose: bool = False,
    gripper=None,
    seed: int = 0,
    camera_view: int | None = None,
) -> Viewer:
    """Start the viewer server for an object (a dataset folder and name, or a grasp file) without
    blocking; returns the :class:`Viewer` (``.server``, ``.url``). ``port=0`` picks a free port."""
    if max_grasps < 0:
        raise ConfigError(f"--max must be >= 0, got {max_grasps}")
    if min_quality is not None and not (0.0 <= min_quality <= 1.0):
        raise ConfigError(f"--min-quality must lie in [0, 1], got {min_quality}")
    try:
        import viser
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise QdgsetError("the viewer needs viser: pip install 'qdgset[viewer]'") from exc
    obj = load_object(target, name)
    view = None
    if camera_view is not None:  # a rendered camera view's point cloud and frustum (docs/observations.md)
        _, views_path, _ = find_views(target, name if name is not None else 0)
        views = read_views(views_path)
        if not 0 <= int(camera_view) < len(views):
            raise ConfigError(f"--camera-view {camera_view}: {views_path} has views 0 to {len(views) - 1}")
        view = view_sample(obj.grasps.transforms, views, int(camera_view))
        view["aspect"] = views.intrinsics.width / views.intrinsics.height
        view["fov"] = 2 * math.atan(0.5 * views.intrinsics.height / views.intrinsics.fy)
    if gripper is not None:  # a name, a spec file, a hand YAML or a spec: overrides the file's record
        obj.gripper = load_any_gripper(gripper)
    try:
        server = viser.ViserServer(host=host, port=port, label=f"qdgset: {obj.name}", verbose=verbose)
    except OSError as exc:
        raise ConfigError(f"cannot serve on {host}:{port} ({exc})") from exc
    actual_port = server.get_port()
    shown_host = "127.0.0.1" if host in ("0.0.0.0", "") else host
    url = f"http://{'[' + shown_host + ']' if ':' in shown_host else shown_host}:{actual_port}/"
    v = Viewer(server=server, url=url, obj=obj,
               filters=Filters(robust_only, float(min_quality or 0.0), int(max_grasps), include_failures),
               screenshot_dir=Path(screenshot_dir) if screenshot_dir is not None else Path.cwd())
    v._order = np.random.default_rng(seed).permutation(len(obj.grasps))
    v._camera_view = view
    try:
        _build_scene(v)
        _build_gui(v)
        v.update()
    except Exception:
        server.stop()
        raise
    return v


def _wxyz(R: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of a rotation matrix (viser's camera frustum takes the
    OpenCV camera frame as it is: +z forward, +y down)."""
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _build_scene(v: Viewer) -> None:
    server = v.server
    server.gui.configure_theme(show_share_button=False, show_logo=False, control_width="medium")
    server.scene.set_up_direction("+z")
    o = v.obj
    server.scene.add_mesh_simple("/object", o.vertices.astype(np.float32), o.faces.astype(np.uint32),
                                 color=OBJECT_COLOR, side="double", flat_shading=False)
    server.scene.add_frame("/object_frame", axes_length=0.02, axes_radius=0.0008, origin_radius=0.0015)
    view = getattr(v, "_camera_view", None)
    if view is not None:
        pts = view["points_object"].astype(np.float32)
        server.scene.add_point_cloud("/camera_view/points", pts, colors=(30, 110, 220), point_size=0.0015)
        T = view["T_object_camera"]
        server.scene.add_camera_frustum("/camera_view/camera", fov=float(view["fov"]), aspect=float(view["aspect"]),
                                        scale=0.03, wxyz=_wxyz(T[:3, :3]), position=T[:3, 3])
    pts = np.concatenate([o.vertices, o.grasps.transforms[:, :3, 3]]) if len(o.grasps) else o.vertices
    lo, hi = o.vertices.min(0), o.vertices.max(0)
    centre = 0.5 * (lo + hi)
    radius = float(np.linalg.norm(pts - centre, axis=1).max()) if len(pts) else 0.2
    radius = max(radius, 0.05)
    d = np.array([1.0, -1.2, 0.8]) / np.linalg.norm([1.0, -1.2, 0.8])
    cam = server.initial_camera
    cam.look_at = centre
    cam.up = (0.0, 0.0, 1.0)
    cam.fov = math.radians(50.0)
    cam.near = max(radius * 0.01, 1e-3)
    cam.far = radius * 100.0
    cam.position = centre + d * radius * 2.4
    v._camera_position = np.asarray(cam.position, float)


def _build_gui(v: Viewer) -> None:
    gui = v.server.gui
    n = len(v.obj.grasps)
    v._gui["status"] = gui.add_markdown(v._status_text())
    gui.add_html(_gradient_html())
    robust = gui.add_checkbox("Robust only", initial_value=v.filters.robust_only)
    failures = gui.add_checkbox("Show failures", initial_value=v.filters.include_failures,
                                hint="also draw grasps that did not succeed (grey)")
    minq = gui.add_slider("Min quality", min=0.0, max=1.0, step=0.05, initial_value=float(v.filters.min_quality))
    cap = max(1, n)
    maxn = gui.add_slider("Max grasps", min=0, max=cap, step=1, initial_value=int(min(v.filters.max_grasps, cap)))
    shot = gui.add_button("Screenshot", hint="save a PNG of the current view (server side) and download it")
    v._gui.update(robust=robust, failures=failures, min_quality=minq, max_grasps=maxn, screenshot=shot)

    robust.on_update(lambda _e: v.update(robust_only=bool(robust.value)))
    failures.on_update(lambda _e: v.update(include_failures=bool(failures.value)))
    minq.on_update(lambda _e: v.update(min_quality=float(minq.value)))
    maxn.on_update(lambda _e: v.update(max_grasps=int(maxn.value)))

    @shot.on_click
    def _(event: Any) -> None:
        client = event.client
        if client is None:
            return
        try:
            path = v.screenshot(client, download=True)
        except Exception as exc:  # noqa: BLE001 - reported to the user in the page
            client.add_notification("Screenshot failed", f"{type(exc).__name__}: {exc}", color="red",
                                    auto_close_seconds=8.0)
            return
        client.add_notification("Screenshot saved", str(path), auto_close_seconds=6.0)


def serve_forever(v: Viewer, *, log=print) -> None:  # pragma: no cover - interactive
    import signal

    def _stop(_sig, _frame):
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _stop)  # `kill` stops the server as cleanly as Ctrl-C
    log(f"qdgset view: {v.obj.name} at {v.url} ({v.shown.size} of {len(v.obj.grasps)} grasps shown; Ctrl-C to stop)")
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        v.stop()
