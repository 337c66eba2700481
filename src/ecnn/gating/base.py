"""The gate: input-dependent softmax weights over the experts, and their combination.

Two mixes of the experts' (calibrated) probabilities ``p_i`` are offered: the paper's linear
``y = sum_i g_i p_i`` and the logit-space ``y = sigmoid(sum_i g_i logit p_i)`` (a weighted
geometric pooling of the odds: a confident expert is not averaged away by undecided ones).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

MIXES = ("linear", "logit")
EPS = 1e-4


class Gate(nn.Module, ABC):
    """Maps a gate input to weights ``g (N, n_experts)`` that sum to 1 per grasp.

    ``input_kind`` says what the gate looks at: ``"none"`` (weights independent of the input),
    ``"image"`` (the whole RGB-D image, one tensor per scene) or ``"crops"`` (one RGB-D crop per
    grasp, centred on it and rotated by its angle). A gate that ``sees_opinions`` also reads the
    experts' (calibrated) qualities of each grasp, so it runs after them.
    """

    kind: ClassVar[str]
    input_kind: ClassVar[str]
    sees_opinions: ClassVar[bool] = False

    def __init__(self, n_experts: int, mix: str = "linear"):
        super().__init__()
        if n_experts < 1:
            raise ValueError(f"a gate needs at least one expert, got n_experts={n_experts}")
        if mix not in MIXES:
            raise ValueError(f"mix must be one of {MIXES}, got {mix!r}")
        self.n_experts, self.mix = n_experts, mix

    @abstractmethod
    def logits(self, x: torch.Tensor | None, n: int) -> torch.Tensor:
        """Unnormalised weights ``(n, n_experts)`` for ``n`` grasps."""

    def forward(
        self, x: torch.Tensor | None, n: int, opinions: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Softmax weights ``(n, n_experts)``; ``opinions`` ``(n, n_experts)``, the experts'
        qualities of the grasps, are read only by a gate that :attr:`sees_opinions`."""
        return torch.softmax(self.logits(x, n), dim=-1)

    def config(self) -> dict[str, Any]:
        """What :func:`ecnn.gating.create` needs to rebuild this gate."""
        return {"kind": self.kind, "n_experts": self.n_experts, "mix": self.mix}


def combine(weights: torch.Tensor, qualities: torch.Tensor, mix: str = "linear") -> torch.Tensor:
    """The ensemble quality of ``(N, n)`` weights and qualities: ``sum_i g_i * y_i``
    (``linear``) or ``sigmoid(sum_i g_i * logit y_i)`` (``logit``)."""
    if mix == "linear":
        return (weights * qualities).sum(dim=-1)
    if mix != "logit":
        raise ValueError(f"mix must be one of {MIXES}, got {mix!r}")
    return torch.sigmoid((weights * torch.logit(qualities, eps=EPS)).sum(dim=-1))


TOLERANCE = 1e-6
"""How far a combined quality may exceed its bound by rounding (float32 weights sum to 1 within
about 1e-7)."""


def upper_bound(qualities: np.ndarray, mix: str = "linear") -> np.ndarray:
    """The highest ensemble quality any weights can give each grasp ``(N,)``: its best expert's
    quality (the weights sum to 1; the logit mix clips qualities at ``EPS``)."""
    best = np.asarray(qualities, dtype=np.float64).max(axis=1)
    return best if mix == "linear" else np.maximum(best, EPS)


def top_within_bound(
    bound: np.ndarray, evaluate: Callable[[np.ndarray], np.ndarray], top: int
) -> tuple[np.ndarray, np.ndarray]:
    """The indices of the ``top`` largest values, best first (ties in index order, as a stable
    sort of all of them), and those values, where ``evaluate(indices)`` gives the values and
    ``bound`` caps each: an index is evaluated only while its bound could still reach the
    ``top``."""
    order = np.argsort(-bound, kind="stable")
    values = np.full(len(bound), -np.inf)
    done = np.zeros(len(bound), dtype=bool)
    batch = order[: max(4 * top, 16)]
    while len(batch):
        values[batch] = evaluate(batch)
        done[batch] = True
        known = np.sort(values[done])
        kth = known[-top] if len(known) >= top else -np.inf
        rest = order[~done[order]]
        batch = rest[bound[rest] >= kth - TOLERANCE]
    found = np.flatnonzero(done)
    best = found[np.argsort(-values[found], kind="stable")][:top]
    return best, values[best]
