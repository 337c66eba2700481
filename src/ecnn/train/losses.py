"""How each expert trains: its input size, its loss and factory options, and the losses."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch
import torch.nn.functional as F

from ecnn.experts.heads import ANGLE_BINS


@dataclass(frozen=True)
class TrainingSpec:
    """How one registered expert trains: input size, loss, factory options."""

    size: int
    loss: str
    options: dict[str, Any] = field(default_factory=dict)


SPECS = {
    "ggcnn": TrainingSpec(300, "bins", {"bins": ANGLE_BINS}),
    "ggcnn2": TrainingSpec(300, "bins", {"bins": ANGLE_BINS}),
    "ggcnn-rgb": TrainingSpec(300, "bins", {"bins": ANGLE_BINS}),
    "grconvnet": TrainingSpec(224, "bins", {"dropout": 0.1, "bins": ANGLE_BINS}),
    "gqcnn": TrainingSpec(96, "cross-entropy"),
}
"""Training settings by expert name (the networks and adapters come from the registry).

The angle-resolved generative experts' ``bins`` loss is, per example, the binary cross-entropy
of every (pixel, bin) success logit against its label, weighted as
:func:`~ecnn.train.targets.angle_targets` says (labelled cells by their share of the grasp,
unknown bins of labelled pixels 0, background a little) and divided by the total weight, plus
the weighted MSE of the bin's width where a success is drawn. Four-head networks (``bins``
None) train with the ``map`` loss, a weighted MSE on the quality map (1 on every labelled
pixel, success or explicit failure, :data:`~ecnn.train.targets.BACKGROUND_WEIGHT` elsewhere)
plus the MSE of the angle and width maps where a success is drawn: the quality head stays the
linear map GG-CNN's read-out expects, while failures and background no longer pull the angle
and width heads towards 0. ``mse`` and ``smooth-l1`` (GG-CNN's and GR-ConvNet's own losses
over all four maps) remain available through :data:`LOSSES`.
"""
LOSSES = ("bins", "map", "mse", "smooth-l1", "cross-entropy")


def example_losses(loss: str, outputs: Any, target: torch.Tensor) -> torch.Tensor:
    """Per-example loss ``(B,)`` (see :data:`SPECS`), or cross-entropy."""
    if loss == "cross-entropy":
        return F.cross_entropy(outputs, target, reduction="none")
    if loss == "bins":
        logits, widths = outputs[0], outputs[1]
        k = logits.shape[1]
        label, weight, width = target[:, :k], target[:, k : 2 * k], target[:, 2 * k :]
        bce = F.binary_cross_entropy_with_logits(logits, label, weight, reduction="none")
        quality = bce.sum(dim=(1, 2, 3)) / weight.sum(dim=(1, 2, 3)).clamp_min(1e-6)
        good = weight * label
        shape = (good * (widths - width) ** 2).sum(dim=(1, 2, 3))
        return quality + shape / good.sum(dim=(1, 2, 3)).clamp_min(1.0)
    if loss == "map":
        weight, mask = target[:, 5:6], target[:, 4:5]
        quality = (weight * (outputs[0] - target[:, 0:1]) ** 2).sum(dim=(1, 2, 3))
        quality = quality / weight.sum(dim=(1, 2, 3)).clamp_min(1e-6)
        shape = sum(
            (mask * (out - target[:, i : i + 1]) ** 2).sum(dim=(1, 2, 3))
            for i, out in enumerate(outputs[1:4], start=1)
        )
        return quality + shape / mask.sum(dim=(1, 2, 3)).clamp_min(1.0)
    error = F.mse_loss if loss == "mse" else F.smooth_l1_loss
    return sum(
        error(out, target[:, i : i + 1], reduction="none").mean(dim=(1, 2, 3))
        for i, out in enumerate(outputs)
    )
