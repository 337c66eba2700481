"""GG-CNN: exact architecture, published key names, fused heads equal to separate heads."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ecnn.experts.ggcnn import GGCNN

PUBLISHED_KEYS = [
    f"{layer}.{p}"
    for layer in (
        "conv1", "conv2", "conv3", "convt1", "convt2", "convt3",
        "pos_output", "cos_output", "sin_output", "width_output",
    )
    for p in ("weight", "bias")
]  # fmt: skip


def test_parameter_count_and_keys():
    net = GGCNN()
    assert sum(p.numel() for p in net.parameters()) == 62_420
    assert sorted(net.state_dict()) == sorted(PUBLISHED_KEYS)
    assert GGCNN(3).conv1.weight.shape == (32, 3, 9, 9)


def test_shapes_300_in_300_out():
    torch.set_num_threads(1)
    net = GGCNN().eval()
    with torch.inference_mode():
        out = net(torch.rand(2, 1, 300, 300))
    assert len(out) == 4
    assert all(o.shape == (2, 1, 300, 300) for o in out)


def test_fused_heads_match_separate_convs():
    torch.manual_seed(1)
    net = GGCNN().eval()
    x = torch.rand(1, 1, 300, 300)
    with torch.inference_mode():
        fused = net(x)
        h = x
        for layer in (net.conv1, net.conv2, net.conv3, net.convt1, net.convt2, net.convt3):
            h = F.relu(layer(h))
        plain = [net.pos_output(h), net.cos_output(h), net.sin_output(h), net.width_output(h)]
    for a, b in zip(fused, plain, strict=True):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


def test_state_dict_round_trip_into_plain_layout():
    net = GGCNN()
    other = GGCNN().to(memory_format=torch.contiguous_format)
    other.load_state_dict(net.state_dict())
    for k, v in net.state_dict().items():
        assert torch.equal(v, other.state_dict()[k])
