"""Gates that ignore the input: simple averaging and the paper's constant learned weights."""

from __future__ import annotations

import torch
from torch import nn

from ecnn.gating.base import Gate


class AverageGate(Gate):
    """``g_i = 1/n``: simple averaging (nothing to train)."""

    kind = "average"
    input_kind = "none"

    def logits(self, x: torch.Tensor | None, n: int) -> torch.Tensor:
        return torch.zeros(n, self.n_experts)


class ConstantGate(Gate):
    """``g = softmax(w)`` with ``n`` learned numbers: the paper's ECNN. Starts at averaging."""

    kind = "constant"
    input_kind = "none"

    def __init__(self, n_experts: int, mix: str = "linear"):
        super().__init__(n_experts, mix)
        self.weight = nn.Parameter(torch.zeros(n_experts))

    def logits(self, x: torch.Tensor | None, n: int) -> torch.Tensor:
        return self.weight.expand(n, -1)
