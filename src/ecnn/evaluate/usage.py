"""How a gate uses its experts: mean weights, top-expert shares, weight entropy."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from ecnn.data.sample import Sample
from ecnn.ensemble import Ensemble
from ecnn.gating.calibration import Stacking
from ecnn.gating.inputs import gate_input
from ecnn.grasp import GraspBatch

TIE = 1e-6
"""Weights within this of the largest count as tied for the top."""


def top_experts(w: np.ndarray) -> np.ndarray:
    """Per grasp the index of the expert with the largest weight, -1 where several tie."""
    top = w.argmax(axis=1)
    tied = (w >= w.max(axis=1, keepdims=True) - TIE).sum(axis=1) > 1
    return np.where(tied, -1, top)


def gate_usage(weights: Sequence[np.ndarray], names: Sequence[str]) -> dict[str, Any]:
    """Usage of a gate from its weights ``(N_s, n)`` on each scene's grasps.

    ``mean_weight`` and ``top_share`` (share of grasps on which an expert alone has the largest
    weight; ``tied_share``: grasps where several tie, as under averaging) per expert;
    ``entropy``: mean weight entropy in nats (``entropy_max`` = ln n, a uniform gate);
    ``mixed_scenes``: scenes whose grasps do not all have the same top expert.
    """
    w = np.concatenate(weights)
    top = top_experts(w)
    entropy = -(w * np.log(np.clip(w, 1e-12, None))).sum(axis=1)
    return {
        "mean_weight": dict(zip(names, w.mean(axis=0).tolist(), strict=True)),
        "top_share": {n: float(np.mean(top == k)) for k, n in enumerate(names)},
        "tied_share": float(np.mean(top == -1)),
        "entropy": float(entropy.mean()),
        "entropy_max": float(np.log(len(names))),
        "mixed_scenes": sum(len(np.unique(top_experts(s))) > 1 for s in weights if len(s)),
        "scenes": len(weights),
    }


def gate_weights_of(ensemble: Ensemble, sample: Sample, grasps: GraspBatch) -> np.ndarray | None:
    """The gate's weights ``(N, n)`` on the grasps; None for stacking. The experts run only
    for a gate that sees their opinions."""
    gate = ensemble.gate
    if isinstance(gate, Stacking):
        return None
    if gate.sees_opinions:
        q = ensemble.expert_qualities(sample, grasps)
        return ensemble.combine(sample, grasps, q).weights
    gate.eval()
    with torch.inference_mode():
        return gate(gate_input(gate, sample, grasps), len(grasps)).double().numpy()
