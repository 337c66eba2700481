"""Validation metrics: IoU detection accuracy of grasp maps, accuracy and AUC of a classifier."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from ecnn.experts.adapters import ImageTransform
from ecnn.experts.angle_maps import AngleMaps, AngleReadout
from ecnn.experts.maps import GraspMaps, MapReadout
from ecnn.grasp import GraspBatch, angle_difference, matches

NEAR = 3.0
"""Pixels within which a true grasp counts as at the same place for the angle error."""


def readout_for(bins: int | None) -> MapReadout | AngleReadout:
    """The uncalibrated read-out of a four-head (``bins`` None) or angle-resolved network."""
    return MapReadout() if bins is None else AngleReadout(bins)


def nearest_angle_errors(
    u: np.ndarray, v: np.ndarray, angle: np.ndarray, truths: GraspBatch, near: float = NEAR
) -> np.ndarray:
    """Angle errors (radians) of angles at pixels ``(u, v)``: the smallest difference to a true
    grasp centred within ``near`` pixels, else to the nearest true grasp (NaN without truths)."""
    if len(u) == 0 or len(truths) == 0:
        return np.full(len(u), np.nan)
    distance = np.hypot(
        np.asarray(u)[:, None] - truths.u[None], np.asarray(v)[:, None] - truths.v[None]
    )
    diff = angle_difference(np.asarray(angle)[:, None], truths.angle[None])
    close = distance <= near
    nearest = diff[np.arange(len(u)), distance.argmin(axis=1)]
    return np.where(close.any(axis=1), np.where(close, diff, np.inf).min(axis=1), nearest)


def angle_errors(maps: GraspMaps | AngleMaps, at: GraspBatch, truths: GraspBatch) -> np.ndarray:
    """Angle errors (radians) of the maps' angle at the centres of the grasps ``at`` (network
    pixels) against the true grasps (:func:`nearest_angle_errors`)."""
    size = maps.quality.shape[0]
    rows = np.clip(np.rint(at.v).astype(int), 0, size - 1)
    cols = np.clip(np.rint(at.u).astype(int), 0, size - 1)
    return nearest_angle_errors(at.u, at.v, maps.angle[rows, cols], truths)


def map_validation(
    readout: MapReadout | AngleReadout,
    outputs: Sequence[torch.Tensor],
    truths: Sequence[GraspBatch],
    failures: Sequence[GraspBatch],
) -> tuple[list[bool], list[tuple[float, int]], list[float]]:
    """Per image, whether the top peak matches a true rectangle; (read-out score, label) of
    every labelled grasp (network pixels), as the expert's output adapter reads them
    (uncalibrated); and the angle error (radians) of the maps at every true grasp's centre."""
    size = outputs[0].shape[-1]
    identity = ImageTransform(0, 0, size, size)
    maps = readout.maps(tuple(o.detach().cpu() for o in outputs), [identity] * len(truths))
    hits, pairs, errors = [], [], []
    for m, good, bad in zip(maps, truths, failures, strict=True):
        top = readout.peaks(m, 1)
        hits.append(bool(len(good)) and bool(len(top)) and bool(matches(top, good)))
        pairs += [(float(s), 1) for s in readout.read(m, good)]
        pairs += [(float(s), 0) for s in readout.read(m, bad)]
        errors += angle_errors(m, good, good).tolist()
    return hits, pairs, errors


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
