"""Training targets of the generative experts: GG-CNN-style grasp maps with explicit negatives."""

from __future__ import annotations

import numpy as np
from skimage.draw import polygon

from ecnn.grasp import GraspBatch

WIDTH_SCALE = 150.0
"""Width maps hold the opening in pixels divided by this (GG-CNN's convention)."""
BACKGROUND_WEIGHT = 0.1
"""Weight of the quality loss where no labelled grasp lies (labelled pixels weigh 1)."""
MAPS = ("pos", "cos", "sin", "width", "grasp_mask", "weight")
"""The target channels: GG-CNN's four maps, where angle and width are defined, loss weights."""


def _centre_thirds(rectangles: np.ndarray) -> tuple[GraspBatch, np.ndarray]:
    grasps = GraspBatch.from_rectangles(rectangles)
    compact = GraspBatch(grasps.data.copy())
    compact.data[:, 3] /= 3.0
    return grasps, compact.rectangles()


def grasp_maps(
    rectangles: np.ndarray, shape: tuple[int, int], negatives: np.ndarray | None = None
) -> np.ndarray:
    """``(6, H, W)`` float32 target maps (see :data:`MAPS`) of good-grasp ``rectangles`` and,
    optionally, failed-grasp ``negatives``.

    Each rectangle is drawn over its centre third along the closing axis (full jaw size), as
    GG-CNN's targets; negatives are drawn first with quality 0, so a pixel where some grasp
    succeeds is a positive (the maps hold the best grasp at each pixel); later positives
    overwrite earlier ones. ``grasp_mask`` is 1 where a positive is drawn; ``weight`` is 1 on
    every labelled pixel and :data:`BACKGROUND_WEIGHT` elsewhere.
    """
    maps = np.zeros((len(MAPS), *shape), dtype=np.float32)
    maps[5] = BACKGROUND_WEIGHT
    if negatives is not None and len(negatives):
        for rect in _centre_thirds(negatives)[1]:
            rr, cc = polygon(rect[:, 1], rect[:, 0], shape)
            maps[5, rr, cc] = 1.0
    if len(rectangles) == 0:
        return maps
    grasps, thirds = _centre_thirds(rectangles)
    for rect, angle, width in zip(thirds, grasps.angle, grasps.width, strict=True):
        rr, cc = polygon(rect[:, 1], rect[:, 0], shape)
        maps[0, rr, cc] = 1.0
        maps[1, rr, cc] = np.cos(2 * angle)
        maps[2, rr, cc] = np.sin(2 * angle)
        maps[3, rr, cc] = min(max(width, 0.0), WIDTH_SCALE) / WIDTH_SCALE
        maps[4, rr, cc] = 1.0
        maps[5, rr, cc] = 1.0
    return maps
