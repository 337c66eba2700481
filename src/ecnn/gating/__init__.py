"""Gates (combiners) of the ensemble: ``average``, ``constant``, ``image``, ``grasp-image``, and
``grasp-image-opinion`` (beyond the paper)."""

from __future__ import annotations

from typing import Any

from ecnn.errors import ConfigError
from ecnn.gating.base import Gate, combine, top_within_bound, upper_bound
from ecnn.gating.cnn import GraspImageGate, ImageGate, OpinionGate
from ecnn.gating.simple import AverageGate, ConstantGate

GATES: dict[str, type[Gate]] = {
    g.kind: g for g in (AverageGate, ConstantGate, ImageGate, GraspImageGate, OpinionGate)
}


def create(kind: str, n_experts: int, **config: Any) -> Gate:
    """A new gate of ``kind`` for ``n_experts`` experts (see :data:`GATES`)."""
    if kind not in GATES:
        raise ConfigError(f"unknown gate {kind!r}; known: {', '.join(GATES)}")
    return GATES[kind](n_experts, **config)


__all__ = ["GATES", "Gate", "combine", "create", "top_within_bound", "upper_bound"]
