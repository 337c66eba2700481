"""Training targets of the generative experts: GG-CNN-style grasp maps."""

from __future__ import annotations

import numpy as np
from skimage.draw import polygon

from ecnn.grasp import GraspBatch

WIDTH_SCALE = 150.0
"""Width maps hold the opening in pixels divided by this (GG-CNN's convention)."""


def grasp_maps(rectangles: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``(4, H, W)`` float32 maps (pos, cos 2θ, sin 2θ, width / 150) of good-grasp rectangles.

    Each rectangle is drawn over its centre third along the closing axis (full jaw size), as
    GG-CNN's targets; later rectangles overwrite earlier ones where they overlap.
    """
    maps = np.zeros((4, *shape), dtype=np.float32)
    grasps = GraspBatch.from_rectangles(rectangles)
    if len(grasps) == 0:
        return maps
    compact = GraspBatch(grasps.data.copy())
    compact.data[:, 3] /= 3.0
    for rect, angle, width in zip(compact.rectangles(), grasps.angle, grasps.width, strict=True):
        rr, cc = polygon(rect[:, 1], rect[:, 0], shape)
        maps[0, rr, cc] = 1.0
        maps[1, rr, cc] = np.cos(2 * angle)
        maps[2, rr, cc] = np.sin(2 * angle)
        maps[3, rr, cc] = min(max(width, 0.0), WIDTH_SCALE) / WIDTH_SCALE
    return maps
