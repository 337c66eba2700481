"""Pinhole camera: pixels + depth <-> world points, image grasps <-> top-down gripper poses.

The camera frame is OpenCV's: x to the right of the image, y down the image, z along the optical
axis. ``depth`` is the z coordinate in that frame (what a depth camera and PyBullet's z-buffer
give). Extrinsics are the 4x4 camera-to-world transform.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ecnn.errors import ConfigError, DataError
from ecnn.grasp import GraspBatch, normalize_angle


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels and the image size."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def from_fov(cls, width: int, height: int, fov_deg: float) -> Intrinsics:
        """Square pixels with the given *vertical* field of view (PyBullet's convention)."""
        f = (height / 2) / math.tan(math.radians(fov_deg) / 2)
        return cls(f, f, width / 2, height / 2, width, height)

    def scaled(self, width: int, height: int) -> Intrinsics:
        """The same lens for an image resized to ``width`` x ``height`` (pixel centres at
        integer coordinates, as OpenCV's resize: ``c' = (c + 0.5) * s - 0.5``)."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
            width,
            height,
        )

    def cropped(self, left: int, top: int, width: int, height: int) -> Intrinsics:
        """The same lens for the crop whose top-left pixel is ``(left, top)``."""
        return Intrinsics(self.fx, self.fy, self.cx - left, self.cy - top, width, height)


@dataclass(frozen=True)
class GripperPose:
    """A top-down parallel-jaw grasp in the world: tip position (m), yaw (rad), opening (m)."""

    position: np.ndarray
    yaw: float
    opening: float


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Camera-to-world transform of a camera at ``eye`` looking at ``target``.

    ``up`` is the world direction that appears at the top of the image.
    """
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ConfigError("look_at: 'up' is parallel to the viewing direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, eye
    return pose


def top_down(height_m: float, target: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Camera-to-world pose looking straight down at ``target`` from ``height_m`` above it.

    Image up is world +y and image right world +x, so a grasp's image angle equals its yaw.
    """
    t = np.asarray(target, dtype=np.float64)
    return look_at(t + [0.0, 0.0, height_m], t, np.array([0.0, 1.0, 0.0]))


@dataclass(frozen=True)
class Camera:
    """Intrinsics plus the camera-to-world pose (4x4)."""

    intrinsics: Intrinsics
    extrinsics: np.ndarray = field(default_factory=lambda: np.eye(4))

    @property
    def width(self) -> int:
        return self.intrinsics.width

    @property
    def height(self) -> int:
        return self.intrinsics.height

    # --- presets -------------------------------------------------------------------------
    @classmethod
    def overhead(
        cls,
        size: int = 300,
        fov_deg: float = 40.0,
        height_m: float = 0.6,
        target: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> Camera:
        """The simulator's camera: straight down from ``height_m``, image up = world +y."""
        return cls(Intrinsics.from_fov(size, size, fov_deg), top_down(height_m, target))

    @classmethod
    def realsense(
        cls, height_m: float = 0.6, target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ) -> Camera:
        """A 640x480 RealSense-D435-like colour camera looking straight down."""
        return cls(Intrinsics(615.0, 615.0, 320.0, 240.0, 640, 480), top_down(height_m, target))

    @classmethod
    def preset(cls, name: str) -> Camera:
        """A camera by preset name: ``sim`` (300x300 overhead) or ``realsense`` (640x480)."""
        presets = {"sim": cls.overhead, "realsense": cls.realsense}
        if name not in presets:
            raise ConfigError(f"--camera: unknown preset {name!r}; known: {sorted(presets)}")
        return presets[name]()

    # --- serialisation -------------------------------------------------------------------
    def to_dict(self) -> dict:
        """A JSON-friendly dict (see :meth:`from_dict`)."""
        i = self.intrinsics
        return {
            "fx": i.fx,
            "fy": i.fy,
            "cx": i.cx,
            "cy": i.cy,
            "width": i.width,
            "height": i.height,
            "extrinsics": self.extrinsics.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict, source: str | Path | None = None) -> Camera:
        """Read the dict that :meth:`to_dict` writes; bad content names ``source``."""
        try:
            intr = Intrinsics(
                float(d["fx"]),
                float(d["fy"]),
                float(d["cx"]),
                float(d["cy"]),
                int(d["width"]),
                int(d["height"]),
            )
            ext = np.asarray(d.get("extrinsics", np.eye(4)), dtype=np.float64)
        except (KeyError, TypeError, ValueError) as e:
            raise DataError(f"camera description is invalid: {e!r}", source) from e
        if ext.shape != (4, 4):
            raise DataError(f"camera extrinsics must be 4x4, got {ext.shape}", source)
        return cls(intr, ext)

    @classmethod
    def load(cls, path: str | Path) -> Camera:
        """A camera from a JSON file written by :meth:`to_dict`."""
        try:
            return cls.from_dict(json.loads(Path(path).read_text()), path)
        except (OSError, json.JSONDecodeError) as e:
            raise DataError(f"cannot read camera file: {e}", path) from e

    def resized(self, width: int, height: int) -> Camera:
        """The camera of the same view resized to ``width`` x ``height``."""
        return Camera(self.intrinsics.scaled(width, height), self.extrinsics)

    def cropped(self, left: int, top: int, width: int, height: int) -> Camera:
        """The camera of a crop whose top-left pixel is ``(left, top)``."""
        return Camera(self.intrinsics.cropped(left, top, width, height), self.extrinsics)

    # --- geometry ------------------------------------------------------------------------
    def deproject(self, u: np.ndarray, v: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` of pixels ``(u, v)`` at camera depth ``depth`` (m)."""
        i = self.intrinsics
        u, v, depth = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (u, v, depth)))
        cam = np.stack([(u - i.cx) / i.fx * depth, (v - i.cy) / i.fy * depth, depth], axis=-1)
        return cam @ self.extrinsics[:3, :3].T + self.extrinsics[:3, 3]

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixels ``(u, v)`` and camera depth of world points ``(..., 3)``."""
        i = self.intrinsics
        pts = np.asarray(points, dtype=np.float64)
        cam = (pts - self.extrinsics[:3, 3]) @ self.extrinsics[:3, :3]
        z = cam[..., 2]
        return cam[..., 0] / z * i.fx + i.cx, cam[..., 1] / z * i.fy + i.cy, z

    def jaw_points(self, grasps: GraspBatch) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World points ``(N, 3)`` of each grasp's centre and of its two jaw ends (half the width
        either side along the grasp angle), all at the grasp depth."""
        a = np.stack([np.cos(grasps.angle), -np.sin(grasps.angle)], axis=1)
        half = a * (grasps.width / 2)[:, None]
        centre = self.deproject(grasps.u, grasps.v, grasps.depth)
        low, high = (
            self.deproject(grasps.u + s * half[:, 0], grasps.v + s * half[:, 1], grasps.depth)
            for s in (-1.0, 1.0)
        )
        return centre, low, high

    def to_world(self, grasps: GraspBatch) -> list[GripperPose]:
        """Top-down gripper poses of image grasps (centre at its depth, jaws at that depth)."""
        centre, low, high = self.jaw_points(grasps)
        axis = high - low
        yaw = np.arctan2(axis[:, 1], axis[:, 0])
        opening = np.linalg.norm(axis, axis=1)
        return [
            GripperPose(centre[k], float(normalize_angle(yaw[k])), float(opening[k]))
            for k in range(len(grasps))
        ]

    def to_image(self, poses: list[GripperPose], quality: np.ndarray | float = 1.0) -> GraspBatch:
        """Image grasps of top-down gripper poses (the inverse of :meth:`to_world`)."""
        if not poses:
            return GraspBatch.empty()
        pos = np.stack([p.position for p in poses])
        yaw = np.array([p.yaw for p in poses])
        half = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
        half *= (np.array([p.opening for p in poses]) / 2)[:, None]
        u, v, d = self.project(pos)
        u0, v0, _ = self.project(pos - half)
        u1, v1, _ = self.project(pos + half)
        du, dv = u1 - u0, v1 - v0
        return GraspBatch.create(u, v, d, np.hypot(du, dv), np.arctan2(-dv, du), quality)

    def metres_per_pixel(self, depth: float) -> float:
        """Size of one pixel on a plane facing the camera at ``depth`` metres."""
        return depth / self.intrinsics.fx
