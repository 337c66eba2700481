"""Gates that look at the image: ImECNN (whole image), GrImECNN (a crop around the grasp) and,
beyond the paper, GrImECNN that also reads the experts' opinions of the grasp."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from ecnn.gating.base import EPS, Gate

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


class OpinionGate(GraspImageGate):
    """GrImECNN that also reads the experts' opinions: a two-layer head sees the crop's features
    beside each expert's calibrated quality of the grasp (as a logit and as a confidence
    ``|2q - 1|``), so it can learn whose opinion to trust where (for example not a depth expert's
    confident "fail" on a crop whose depth is missing). The head's last layer starts at zero:
    training starts at averaging."""

    kind = "grasp-image-opinion"
    sees_opinions = True

    def __init__(self, n_experts: int, size: int = 64, **options: Any):
        super().__init__(n_experts, size, **options)
        features = 2 * self.width
        self.drop = nn.Dropout(self.dropout)
        self.head = nn.Sequential(
            nn.Linear(features + 2 * n_experts, features),
            nn.ReLU(inplace=True),
            nn.Linear(features, n_experts),
        )
        nn.init.zeros_(self.head[2].weight)
        nn.init.zeros_(self.head[2].bias)

    def logits(self, x: torch.Tensor | None, n: int) -> torch.Tensor:
        raise ValueError("the grasp-image-opinion gate needs the experts' opinions")

    def forward(
        self, x: torch.Tensor | None, n: int, opinions: torch.Tensor | None = None
    ) -> torch.Tensor:
        if x is None or x.ndim != 4 or x.shape[0] != n:
            raise ValueError(f"{self.kind} gate needs ({n}, 4, size, size) crops")
        if opinions is None or tuple(opinions.shape) != (n, self.n_experts):
            raise ValueError(f"{self.kind} gate needs ({n}, {self.n_experts}) expert opinions")
        q = opinions.float()
        seen = [self.drop(self.trunk(x)), torch.logit(q, eps=EPS), (2 * q - 1).abs()]
        return torch.softmax(self.head(torch.cat(seen, dim=1)), dim=-1)
