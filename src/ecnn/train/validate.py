"""Validation metrics: IoU detection accuracy of grasp maps, accuracy and AUC of a classifier."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from scipy import ndimage

from ecnn.experts.adapters import ImageTransform
from ecnn.experts.maps import MapReadout
from ecnn.grasp import GraspBatch, matches
from ecnn.train.targets import WIDTH_SCALE


def best_grasp(maps: Sequence[np.ndarray]) -> GraspBatch:
    """The top grasp of one image's ``(pos, cos, sin, width)`` maps, each ``(H, W)``.

    GG-CNN's read-out: Gaussian filter (σ=2) on the quality, its argmax, angle
    ``atan2(sin, cos) / 2``, width ``× 150``, jaw half the width.
    """
    pos, cos, sin, width = (np.asarray(m, dtype=np.float64) for m in maps)
    quality = ndimage.gaussian_filter(pos, 2.0)
    v, u = np.unravel_index(int(np.argmax(quality)), quality.shape)
    angle = np.arctan2(sin[v, u], cos[v, u]) / 2
    return GraspBatch.create([u], [v], 0.0, width[v, u] * WIDTH_SCALE, angle, quality[v, u])


def map_hits(outputs: Sequence[torch.Tensor], truths: Sequence[GraspBatch]) -> list[bool]:
    """Per image: does the top grasp of the network's maps match a true rectangle?"""
    maps = [o.detach().cpu().numpy()[:, 0] for o in outputs]
    return [
        bool(len(t)) and matches(best_grasp([m[i] for m in maps]), t) for i, t in enumerate(truths)
    ]


def map_readouts(
    outputs: Sequence[torch.Tensor], truths: Sequence[GraspBatch], failures: Sequence[GraspBatch]
) -> list[tuple[float, int]]:
    """(read-out score, label) of every labelled grasp (network pixels) on the network's maps,
    as the expert's output adapter reads them (uncalibrated)."""
    size = outputs[0].shape[-1]
    readout = MapReadout()
    identity = ImageTransform(0, 0, size, size)
    maps = readout.maps(tuple(o.detach().cpu() for o in outputs), [identity] * len(truths))
    pairs: list[tuple[float, int]] = []
    for m, good, bad in zip(maps, truths, failures, strict=True):
        pairs += [(float(s), 1) for s in readout.read(m, good)]
        pairs += [(float(s), 0) for s in readout.read(m, bad)]
    return pairs


def auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve: P(positive scores above negative), ties half; NaN if one class."""
    scores, labels = np.asarray(scores, dtype=np.float64), np.asarray(labels).astype(bool)
    positives, negatives = scores[labels], np.sort(scores[~labels])
    if len(positives) == 0 or len(negatives) == 0:
        return float("nan")
    below = np.searchsorted(negatives, positives, side="left")
    tied = np.searchsorted(negatives, positives, side="right") - below
    return float((below + 0.5 * tied).sum() / (len(positives) * len(negatives)))


def classifier_metrics(scores: np.ndarray, labels: np.ndarray) -> dict[str, float]:
    """Accuracy at 0.5 and AUC of success probabilities ``scores`` against 0/1 ``labels``."""
    scores, labels = np.asarray(scores, dtype=np.float64), np.asarray(labels)
    if len(labels) == 0:
        return {"accuracy": float("nan"), "auc": float("nan")}
    accuracy = float(np.mean((scores > 0.5) == labels.astype(bool)))
    return {"accuracy": accuracy, "auc": auc(scores, labels)}
