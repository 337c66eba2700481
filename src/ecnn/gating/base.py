"""The gate: input-dependent softmax weights over the experts, and their combination."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar

import torch
from torch import nn


class Gate(nn.Module, ABC):
    """Maps a gate input to weights ``g (N, n_experts)`` that sum to 1 per grasp.

    ``input_kind`` says what the gate looks at: ``"none"`` (weights independent of the input),
    ``"image"`` (the whole RGB-D image, one tensor per scene) or ``"crops"`` (one RGB-D crop per
    grasp, centred on it and rotated by its angle).
    """

    kind: ClassVar[str]
    input_kind: ClassVar[str]

    def __init__(self, n_experts: int):
        super().__init__()
        if n_experts < 1:
            raise ValueError(f"a gate needs at least one expert, got n_experts={n_experts}")
        self.n_experts = n_experts

    @abstractmethod
    def logits(self, x: torch.Tensor | None, n: int) -> torch.Tensor:
        """Unnormalised weights ``(n, n_experts)`` for ``n`` grasps."""

    def forward(self, x: torch.Tensor | None, n: int) -> torch.Tensor:
        """Softmax weights ``(n, n_experts)``."""
        return torch.softmax(self.logits(x, n), dim=-1)

    def config(self) -> dict[str, Any]:
        """What :func:`ecnn.gating.create` needs to rebuild this gate."""
        return {"kind": self.kind, "n_experts": self.n_experts}


def combine(weights: torch.Tensor, qualities: torch.Tensor) -> torch.Tensor:
    """The ensemble quality ``y = sum_i g_i * y_i`` for ``(N, n)`` weights and qualities."""
    return (weights * qualities).sum(dim=-1)
