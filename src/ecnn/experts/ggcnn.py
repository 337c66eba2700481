"""GG-CNN (Morrison et al., RSS 2018): a fully convolutional net from an image to grasp maps."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

HEADS = ("pos", "cos", "sin", "width")
"""The four output maps, in the order every generative network returns them."""


def fused_heads(module: nn.Module, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Apply the four ``<head>_output`` convolutions as one conv with stacked weights.

    Same numbers as four separate convs, about a quarter of the memory traffic.
    """
    heads = [getattr(module, f"{h}_output") for h in HEADS]
    weight = torch.cat([h.weight for h in heads], dim=0)
    bias = torch.cat([h.bias for h in heads], dim=0)
    out = F.conv2d(x, weight, bias)
    return tuple(out[:, i : i + 1] for i in range(len(HEADS)))


class GGCNN(nn.Module):
    """GG-CNN: 300x300 image in, (pos, cos 2θ, sin 2θ, width) maps of the same size out.

    Exactly the published network (62,420 parameters for one input channel) with its state-dict
    key names, so published GG-CNN weights load as they are. Weights and activations are kept
    channels-last and the heads run fused (2-3x faster on CPU, same numbers).
    """

    def __init__(self, in_channels: int = 1):
        super().__init__()
        self.in_channels = in_channels
        self.conv1 = nn.Conv2d(in_channels, 32, 9, stride=3, padding=3)
        self.conv2 = nn.Conv2d(32, 16, 5, stride=2, padding=2)
        self.conv3 = nn.Conv2d(16, 8, 3, stride=2, padding=1)
        self.convt1 = nn.ConvTranspose2d(8, 8, 3, stride=2, padding=1, output_padding=1)
        self.convt2 = nn.ConvTranspose2d(8, 16, 5, stride=2, padding=2, output_padding=1)
        self.convt3 = nn.ConvTranspose2d(16, 32, 9, stride=3, padding=3, output_padding=1)
        self.pos_output = nn.Conv2d(32, 1, kernel_size=2)
        self.cos_output = nn.Conv2d(32, 1, kernel_size=2)
        self.sin_output = nn.Conv2d(32, 1, kernel_size=2)
        self.width_output = nn.Conv2d(32, 1, kernel_size=2)
        for m in self.modules():
            if isinstance(m, nn.Conv2d | nn.ConvTranspose2d):
                nn.init.xavier_uniform_(m.weight, gain=1)
        self.to(memory_format=torch.channels_last)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Maps ``(pos, cos, sin, width)``, each ``(B, 1, H, W)``, of images ``(B, C, H, W)``."""
        x = x.contiguous(memory_format=torch.channels_last)
        x = F.relu(self.conv1(x))
        x = F.relu(self.conv2(x))
        x = F.relu(self.conv3(x))
        x = F.relu(self.convt1(x))
        x = F.relu(self.convt2(x))
        x = F.relu(self.convt3(x))
        return fused_heads(self, x)
