"""Training targets of the generative experts: GG-CNN-style grasp maps with explicit negatives,
and per-angle-bin targets of the angle-resolved head."""

from __future__ import annotations

import numpy as np
from skimage.draw import polygon

from ecnn.experts.angle_maps import bin_weights
from ecnn.grasp import GraspBatch, angle_difference

WIDTH_SCALE = 150.0
"""Width maps hold the opening in pixels divided by this (GG-CNN's convention)."""
BACKGROUND_WEIGHT = 0.1
"""Weight of the quality loss where no labelled grasp lies (labelled pixels weigh 1)."""
AMBIGUOUS_ANGLE = np.deg2rad(30.0)
"""Positives at one pixel further apart than this leave its regressed angle unsupervised."""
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
    succeeds is a positive (the maps hold the best grasp at each pixel). ``grasp_mask`` is 1
    where a positive is drawn and its angle is unambiguous: a pixel where two positives
    disagree by more than :data:`AMBIGUOUS_ANGLE` keeps quality 1 but gets no angle or width
    loss (one regressed angle has no right answer there: two perpendicular axes of a box have
    opposite cos 2θ, and their mean is neither). ``weight`` is 1 on every labelled pixel and
    :data:`BACKGROUND_WEIGHT` elsewhere.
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
    angle = np.full(shape, np.nan)
    ambiguous = np.zeros(shape, dtype=bool)
    for rect, a, width in zip(thirds, grasps.angle, grasps.width, strict=True):
        rr, cc = polygon(rect[:, 1], rect[:, 0], shape)
        drawn = ~np.isnan(angle[rr, cc])
        ambiguous[rr[drawn], cc[drawn]] |= (
            angle_difference(angle[rr[drawn], cc[drawn]], a) > AMBIGUOUS_ANGLE
        )
        angle[rr, cc] = a
        maps[0, rr, cc] = 1.0
        maps[1, rr, cc] = np.cos(2 * a)
        maps[2, rr, cc] = np.sin(2 * a)
        maps[3, rr, cc] = min(max(width, 0.0), WIDTH_SCALE) / WIDTH_SCALE
        maps[4, rr, cc] = 1.0
        maps[5, rr, cc] = 1.0
    maps[4, ambiguous] = 0.0
    return maps


def angle_targets(
    grasps: GraspBatch, success: np.ndarray, shape: tuple[int, int], bins: int
) -> np.ndarray:
    """``(3K, H, W)`` uint8 targets of an angle-resolved head: per bin the label (0/1), its loss
    weight (0-255 for 0-1) and the opening width in pixels (0-255), of labelled ``grasps``
    (network pixels) whose successes are ``success``.

    Each grasp is drawn over its centre third along the closing axis (full jaw size), as GG-CNN's
    targets, into the two bins nearest its angle with the linear weights the read-out
    interpolates with (:func:`~ecnn.experts.angle_maps.bin_weights`). A cell where any grasp
    succeeds is a success (weight: the largest of its successes'; width: that success's),
    else a failure where a failure is drawn. Cells of a pixel that holds labels in other bins
    only are unknown (weight 0): a pixel good at one angle says nothing about another. Pixels
    without any label (beyond the dense candidates: background) weigh
    :data:`BACKGROUND_WEIGHT` in every bin, as failures.
    """
    h, w = shape
    good = np.zeros((bins, h, w), dtype=np.float32)
    bad = np.zeros((bins, h, w), dtype=np.float32)
    width = np.zeros((bins, h, w), dtype=np.float32)
    if len(grasps):
        thirds = _centre_thirds(grasps.rectangles())[1]
        b0, b1, t = bin_weights(grasps.angle, bins)
        for i in np.argsort(success, kind="stable"):  # failures first
            rr, cc = polygon(thirds[i, :, 1], thirds[i, :, 0], shape)
            for b, share in ((b0[i], 1.0 - t[i]), (b1[i], t[i])):
                if share <= 0:
                    continue
                if success[i]:
                    stronger = good[b, rr, cc] < share
                    good[b, rr[stronger], cc[stronger]] = share
                    width[b, rr[stronger], cc[stronger]] = grasps.width[i]
                else:
                    bad[b, rr, cc] = np.maximum(bad[b, rr, cc], share)
    label = good > 0
    weight = np.where(label, good, bad)
    unlabelled = ~(weight > 0).any(axis=0)
    weight[:, unlabelled] = BACKGROUND_WEIGHT
    out = np.empty((3 * bins, h, w), dtype=np.uint8)
    out[:bins] = label
    out[bins : 2 * bins] = np.rint(weight * 255)
    out[2 * bins :] = np.rint(np.clip(width, 0, 255))
    return out
