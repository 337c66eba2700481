"""GQ-CNN 4.0-PJ-style network: two streams, logits of two classes."""

from __future__ import annotations

import pytest
import torch

from ecnn.experts.gqcnn import GQCNN


def test_shapes_and_parameter_count():
    net = GQCNN().eval()
    # conv 9,5 -> 84, pool -> 42, conv 5,5 -> 34, pool -> 17: fc3 sees 17*17*16 inputs
    assert net.fc3.in_features == 17 * 17 * 16
    assert sum(p.numel() for p in net.parameters()) == 631_410
    with torch.inference_mode():
        out = net(torch.rand(3, 1, 96, 96), torch.rand(3, 1))
    assert out.shape == (3, 2)


def test_pose_input_matters():
    torch.manual_seed(0)
    net = GQCNN().eval()
    img = torch.rand(1, 1, 96, 96)
    with torch.inference_mode():
        a = net(img, torch.zeros(1, 1))
        b = net(img, torch.full((1, 1), 5.0))
    assert not torch.allclose(a, b)


def test_other_crop_sizes_and_too_small():
    assert GQCNN(64)(torch.rand(1, 1, 64, 64), torch.rand(1, 1)).shape == (1, 2)
    with pytest.raises(ValueError, match="too small"):
        GQCNN(20)
