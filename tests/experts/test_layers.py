"""The transposed convolution with its bias added afterwards equals torch's own, bit for bit."""

import pytest
import torch
from torch import nn

from ecnn.experts.layers import ConvTranspose2d


@pytest.mark.parametrize(
    ("c_in", "c_out", "kernel", "stride", "padding", "output_padding"),
    [(16, 32, 9, 3, 3, 1), (64, 32, 4, 2, 1, 1), (16, 16, 9, 1, 4, 0), (8, 8, 3, 2, 1, 1)],
)
def test_same_outputs_and_state_as_torch(c_in, c_out, kernel, stride, padding, output_padding):
    torch.manual_seed(0)
    ours = ConvTranspose2d(c_in, c_out, kernel, stride, padding, output_padding)
    theirs = nn.ConvTranspose2d(c_in, c_out, kernel, stride, padding, output_padding)
    theirs.load_state_dict(ours.state_dict())
    assert ours.state_dict().keys() == theirs.state_dict().keys()
    for layout in (torch.contiguous_format, torch.channels_last):
        ours.to(memory_format=layout), theirs.to(memory_format=layout)
        x = torch.randn(2, c_in, 20, 20).contiguous(memory_format=layout)
        with torch.inference_mode():
            assert torch.equal(ours(x), theirs(x))


def test_without_bias_and_with_output_size():
    torch.manual_seed(1)
    ours = ConvTranspose2d(4, 4, 3, stride=2, padding=1, bias=False)
    theirs = nn.ConvTranspose2d(4, 4, 3, stride=2, padding=1, bias=False)
    theirs.load_state_dict(ours.state_dict())
    x = torch.randn(1, 4, 7, 7)
    assert torch.equal(ours(x), theirs(x))
    assert ours(x, output_size=[14, 14]).shape[-2:] == (14, 14)
    assert torch.equal(ours(x, output_size=[14, 14]), theirs(x, output_size=[14, 14]))


def test_gradients_reach_weight_and_bias():
    layer = ConvTranspose2d(2, 3, 3, stride=2)
    layer(torch.randn(1, 2, 5, 5)).sum().backward()
    assert layer.weight.grad is not None and layer.bias.grad is not None
    assert torch.allclose(layer.bias.grad, torch.full((3,), 11.0 * 11.0))
