"""Gates that look at the image: ImECNN (whole image) and GrImECNN (a crop around the grasp)."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from ecnn.gating.base import Gate

IN_CHANNELS = 4  # depth, R, G, B


def _block(c_in: int, c_out: int, kernel: int) -> list[nn.Module]:
    conv = nn.Conv2d(c_in, c_out, kernel, stride=2, padding=kernel // 2, bias=False)
    return [conv, nn.GroupNorm(min(4, c_out), c_out), nn.ReLU(inplace=True)]


def _trunk(width: int) -> nn.Sequential:
    """A small CNN: the input normalised per channel (batch statistics, kept for inference),
    four strided convolutions with group normalisation, and global average pooling."""
    return nn.Sequential(
        nn.BatchNorm2d(IN_CHANNELS),
        *_block(IN_CHANNELS, width, 5),
        *_block(width, 2 * width, 3),
        *_block(2 * width, 2 * width, 3),
        *_block(2 * width, 2 * width, 3),
        nn.AdaptiveAvgPool2d(1),
        nn.Flatten(),
    )


class _CNNGate(Gate):
    """A CNN trunk and a linear head; the head starts at zero, so training starts at averaging."""

    def __init__(
        self,
        n_experts: int,
        size: int = 64,
        width: int = 16,
        dropout: float = 0.2,
        mix: str = "linear",
    ):
        super().__init__(n_experts, mix)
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

    def __init__(self, n_experts: int, size: int = 64, **options: Any):
        if not 64 <= size <= 128:
            raise ValueError(f"grasp-image gate crop size must be 64-128, got {size}")
        super().__init__(n_experts, size, **options)

    def logits(self, x: torch.Tensor | None, n: int) -> torch.Tensor:
        if x is None or x.ndim != 4 or x.shape[0] != n:
            raise ValueError(f"GraspImageGate needs ({n}, 4, size, size) crops")
        return self.head(self.trunk(x))
