"""Grasps in the robot's base frame: the pose of a parallel-jaw gripper for an image grasp.

Frames (all right-handed, metres):

- camera optical frame (OpenCV/ROS): x right in the image, y down the image, z forward along
  the optical axis; depth is the z coordinate.
- base frame: whatever the camera-to-base transform (``--extrinsics``, the hand-eye calibration)
  maps into; without one, the camera's own frame (presets: the simulator's world).
- gripper frame (the Panda hand's, the usual ROS convention): origin at the point between the
  fingertips, z = approach (from the wrist towards the object, the camera's optical axis: a
  planar grasp is perpendicular to the image plane, so top-down for a camera looking down),
  y = closing axis (the fingers move along ±y), x = y × z. A parallel-jaw grasp is symmetric:
  the pose turned by π about its z axis is the same grasp.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ecnn.camera import Camera
from ecnn.grasp import GraspBatch


@dataclass(frozen=True)
class RobotGrasp:
    """A gripper pose in the base frame: tip position (m), rotation (gripper axes as columns),
    opening width (m) and quality."""

    position: np.ndarray
    rotation: np.ndarray
    width: float
    quality: float

    @property
    def quaternion(self) -> np.ndarray:
        """The rotation as a unit quaternion ``(x, y, z, w)``."""
        return Rotation.from_matrix(self.rotation).as_quat()

    @property
    def approach(self) -> np.ndarray:
        """Unit vector the gripper moves along to reach the grasp (its z axis)."""
        return self.rotation[:, 2]

    @property
    def closing(self) -> np.ndarray:
        """Unit vector the fingers close along (its y axis)."""
        return self.rotation[:, 1]

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly description (``position``, ``quaternion``, ``width``, ``approach``,
        ``closing``, ``quality``)."""
        return {
            "position": self.position.tolist(),
            "quaternion": self.quaternion.tolist(),
            "width": self.width,
            "approach": self.approach.tolist(),
            "closing": self.closing.tolist(),
            "quality": self.quality,
        }


def robot_grasps(camera: Camera, grasps: GraspBatch) -> list[RobotGrasp]:
    """The base-frame gripper pose of each image grasp (``camera.extrinsics`` = camera-to-base).

    The centre pixel at the grasp depth is the tip position; the jaw ends, half the width either
    side along the grasp angle at the same depth, give the closing axis and the opening.
    """
    centre, low, high = camera.jaw_points(grasps)
    closing = high - low
    width = np.linalg.norm(closing, axis=1)
    approach = camera.extrinsics[:3, 2] / np.linalg.norm(camera.extrinsics[:3, 2])
    out = []
    for k in range(len(grasps)):
        y = closing[k] / width[k] if width[k] > 0 else camera.extrinsics[:3, 0]
        rotation = np.stack([np.cross(y, approach), y, approach], axis=1)
        out.append(RobotGrasp(centre[k], rotation, float(width[k]), float(grasps.quality[k])))
    return out
