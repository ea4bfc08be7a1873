"""Pinhole cameras around an object: intrinsics, the camera pose ``T_object_camera`` and the
viewpoints a render uses (docs/observations.md).

Convention (OpenCV, docs/conventions.md): the camera frame has ``+z`` forward (the optical axis),
``+x`` right and ``+y`` down in the image; pixel ``(row, col)`` has its centre at image coordinates
``(u, v) = (col, row)``, and a camera-frame point ``p`` projects to ``u = fx p_x / p_z + cx``,
``v = fy p_y / p_z + cy``. ``T_object_camera`` is the camera frame in the object's mesh frame (the
frame the grasps are in), so a grasp in the camera frame is ``inv(T_object_camera) @ T_object_gripper``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qdgset.errors import ConfigError


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera: image size (pixels) and focal lengths / principal point (pixels)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if int(self.width) < 1 or int(self.height) < 1:
            raise ConfigError(f"image size must be at least 1 x 1 pixel, got {self.width} x {self.height}")
        if not (self.fx > 0 and self.fy > 0 and math.isfinite(self.fx) and math.isfinite(self.fy)):
            raise ConfigError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if not (math.isfinite(self.cx) and math.isfinite(self.cy)):
            raise ConfigError("the principal point must be finite")

    @classmethod
    def from_fov(cls, width: int, height: int, fov_deg: float) -> "Intrinsics":
        """Square pixels, principal point at the image centre, ``fov_deg`` the horizontal field of view."""
        if not (0.0 < float(fov_deg) < 180.0):
            raise ConfigError(f"field of view must be in (0, 180) degrees, got {fov_deg}")
        if int(width) < 1 or int(height) < 1:
            raise ConfigError(f"image size must be at least 1 x 1 pixel, got {width} x {height}")
        f = 0.5 * int(width) / math.tan(math.radians(float(fov_deg)) / 2)
        return cls(int(width), int(height), f, f, (int(width) - 1) / 2, (int(height) - 1) / 2)

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def as_array(self) -> np.ndarray:
        """``(fx, fy, cx, cy)``."""
        return np.array([self.fx, self.fy, self.cx, self.cy], dtype=np.float64)

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """(n,2) image coordinates ``(u, v)`` of camera-frame points (n,3) in front of the camera."""
        p = np.asarray(points_camera, dtype=np.float64).reshape(-1, 3)
        return np.stack([self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy], axis=1)

    def ray_directions(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """(n,3) camera-frame directions through pixel centres, scaled so that ``z = 1``: a hit at
        distance ``t`` along one has depth ``t``."""
        return np.stack([(np.asarray(cols, float) - self.cx) / self.fx, (np.asarray(rows, float) - self.cy) / self.fy,
                         np.ones(len(rows))], axis=1)


def look_at(eye: np.ndarray, target: np.ndarray, roll: float = 0.0, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """``T_object_camera`` of a camera at ``eye`` looking at ``target`` (object frame, m), turned by
    ``roll`` (rad) about its optical axis; with ``roll = 0`` the image's up is ``up`` as far as it
    can be (another axis when the camera looks along ``up``)."""
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    n = np.linalg.norm(z)
    if n == 0:
        raise ValueError("the camera sits on its target")
    z /= n
    u = np.asarray(up, dtype=np.float64)
    if abs(float(np.dot(z, u))) > 0.999:
        u = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, u)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # image down: -up
    c, s = math.cos(roll), math.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def fill_distance(radius: float, intr: Intrinsics, fill: float) -> float:
    """Distance (m) at which a sphere of ``radius`` spans ``fill`` of the image's smaller side."""
    if not (0.0 < fill <= 1.0):
        raise ConfigError(f"fill must be in (0, 1], got {fill}")
    f_px, side = (intr.fy, intr.height) if intr.height <= intr.width else (intr.fx, intr.width)
    half = 0.5 * fill * side  # projected radius in pixels: f r / sqrt(d^2 - r^2)
    return float(radius * math.sqrt(1.0 + (f_px / half) ** 2))


def view_directions(n: int, rng: np.random.Generator, *, hemisphere: bool) -> np.ndarray:
    """(n,3) unit vectors from the object's centre to the cameras, uniform on the sphere or on the
    upper hemisphere (``z ≥ 0`` of the mesh frame: gravity is ``-z`` in a trial)."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    if hemisphere:
        d[:, 2] = np.abs(d[:, 2])
    return d
