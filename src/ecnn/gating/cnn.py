"""Gates that look at the image: ImECNN (whole image) and GrImECNN (a crop around the grasp)."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from ecnn.gating.base import Gate

IN_CHANNELS = 4  # depth, R, G, B


def _trunk(width: int) -> nn.Sequential:
    """A small CNN: three strided convolutions and global average pooling."""
    return nn.Sequential(
        nn.Conv2d(IN_CHANNELS, width, 5, stride=2, padding=2),
        nn.ReLU(inplace=True),
        nn.Conv2d(width, 2 * width, 3, stride=2, padding=1),
        nn.ReLU(inplace=True),
        nn.Conv2d(2 * width, 2 * width, 3, stride=2, padding=1),
        nn.ReLU(inplace=True),
        nn.AdaptiveAvgPool2d(1),
        nn.Flatten(),
    )


class _CNNGate(Gate):
    """A CNN trunk and a linear head; the head starts at zero, so training starts at averaging."""

    def __init__(self, n_experts: int, size: int = 64, width: int = 16, dropout: float = 0.2):
        super().__init__(n_experts)
        self.size, self.width, self.dropout = size, width, dropout
        self.trunk = _trunk(width)
        self.head = nn.Sequential(nn.Dropout(dropout), nn.Linear(2 * width, n_experts))
        nn.init.zeros_(self.head[1].weight)
        nn.init.zeros_(self.head[1].bias)

    def config(self) -> dict[str, Any]:
        return {**super().config(), "size": self.size, "width": self.width, "dropout": self.dropout}


class ImageGate(_CNNGate):
    """ImECNN: weights from the whole RGB-D image, downsampled to ``size`` x ``size``.

    The input is one image ``(1, 4, size, size)`` for all ``n`` grasps of a scene, or one image
    per grasp ``(n, 4, size, size)`` (training batches mixing scenes).
    """

    kind = "image"
    input_kind = "image"

    def logits(self, x: torch.Tensor | None, n: int) -> torch.Tensor:
        if x is None or x.ndim != 4 or x.shape[0] not in (1, n):
            raise ValueError(f"ImageGate needs a (1, 4, size, size) or ({n}, 4, size, size) image")
        return self.head(self.trunk(x)).expand(n, -1)


class GraspImageGate(_CNNGate):
    """GrImECNN: weights from an RGB-D crop centred on each grasp and rotated by its angle."""

    kind = "grasp-image"
    input_kind = "crops"

    def __init__(self, n_experts: int, size: int = 64, width: int = 16, dropout: float = 0.2):
        if not 64 <= size <= 128:
            raise ValueError(f"grasp-image gate crop size must be 64-128, got {size}")
        super().__init__(n_experts, size, width, dropout)

    def logits(self, x: torch.Tensor | None, n: int) -> torch.Tensor:
        if x is None or x.ndim != 4 or x.shape[0] != n:
            raise ValueError(f"GraspImageGate needs ({n}, 4, size, size) crops")
        return self.head(self.trunk(x))
