"""Output heads of the generative networks: GG-CNN's four maps, or angle-resolved quality bins.

The published networks end in four 2x2 convolutions ``{pos,cos,sin,width}_output`` (one regressed
angle per pixel). The angle-resolved head (``bins_output``) is one 2x2 convolution with ``2K``
outputs: a success logit for each of ``K`` angle bins over ``[-pi/2, pi/2)`` and an opening
width for each bin, as Dex-Net's FC-GQ-CNN predicts one quality per pixel per angle bin. A pixel
where a box closes along either side, or a round object along any axis, then has one right
answer per bin instead of an average of perpendicular angles.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
import torch.nn.functional as F
from torch import nn

HEADS = ("pos", "cos", "sin", "width")
"""The four published output maps, in the order the four-head networks return them."""
ANGLE_BINS = 16
"""Angle bins of the angle-resolved head (FC-GQ-CNN's choice: 11.25 degrees each)."""


def add_heads(module: nn.Module, channels: int, bins: int | None, kernel: int = 2) -> None:
    """Give ``module`` the four published heads (``bins`` None) or the angle-resolved head,
    convolutions of side ``kernel`` (GG-CNN and GR-ConvNet: 2, GG-CNN2: 1)."""
    if bins is None:
        for h in HEADS:
            setattr(module, f"{h}_output", nn.Conv2d(channels, 1, kernel_size=kernel))
        return
    if bins < 4 or bins % 4:
        raise ValueError(f"bins must be a positive multiple of 4, got {bins}")
    module.bins_output = nn.Conv2d(channels, 2 * bins, kernel_size=kernel)


def fused_heads(module: nn.Module, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """The four ``<head>_output`` convolutions applied as one conv with stacked weights.

    Same numbers as four separate convs, about a quarter of the memory traffic.
    """
    heads = [getattr(module, f"{h}_output") for h in HEADS]
    weight = torch.cat([h.weight for h in heads], dim=0)
    bias = torch.cat([h.bias for h in heads], dim=0)
    out = F.conv2d(x, weight, bias)
    return tuple(out[:, i : i + 1] for i in range(len(HEADS)))


def apply_heads(module: nn.Module, x: torch.Tensor, bins: int | None) -> tuple[torch.Tensor, ...]:
    """``(pos, cos, sin, width)`` maps ``(B, 1, H, W)`` each, or, with ``bins``, the success
    logits and widths ``(B, K, H, W)`` of the angle-resolved head."""
    if bins is None:
        return fused_heads(module, x)
    out = module.bins_output(x)
    return out[:, :bins], out[:, bins:]


def head_keys(keys: Iterable[str]) -> set[str]:
    """The state-dict keys of output heads (four-head or angle-resolved) among ``keys``."""
    names = {f"{h}_output" for h in (*HEADS, "bins")}
    return {k for k in keys if k.split(".")[0] in names}
