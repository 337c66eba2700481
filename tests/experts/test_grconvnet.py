"""GR-ConvNet v3: parameter count, key names, layer shapes as in the published arch.txt."""

from __future__ import annotations

import re

import torch

from ecnn.experts.grconvnet import GRConvNet


def test_parameter_count_and_keys():
    net = GRConvNet()
    assert sum(p.numel() for p in net.parameters()) == 479_156
    layers = {k.rsplit(".", 1)[0] for k in net.state_dict()}
    expected = {f"conv{i}" for i in range(1, 7)} | {f"bn{i}" for i in range(1, 6)}
    expected |= {f"res{i}.{n}" for i in range(1, 6) for n in ("conv1", "bn1", "conv2", "bn2")}
    expected |= {f"{h}_output" for h in ("pos", "cos", "sin", "width")}
    assert layers == expected


def test_channel_width_configurable():
    net = GRConvNet(channels=32)
    assert net.conv3.out_channels == 128
    assert sum(p.numel() for p in net.parameters()) > 479_156


def test_layers_match_published_summary(shared_data):
    """Every parameterised layer of arch.txt, in order, with its output shape and count."""
    text = (shared_data / "weights/grconvnet3-cornell-rgbd-ch16/arch.txt").read_text()
    rows = re.findall(
        r"(Conv2d|BatchNorm2d|ConvTranspose2d)-\d+\s+\[-1, ([\d, ]+)\]\s+([\d,]+)", text
    )
    expected = [
        (kind, tuple(int(x) for x in shape.split(",")), int(n.replace(",", "")))
        for kind, shape, n in rows
    ]
    net = GRConvNet().eval()
    seen = []
    hooks = [
        m.register_forward_hook(
            lambda m, i, o: seen.append(
                (type(m).__name__, tuple(o.shape[1:]), sum(p.numel() for p in m.parameters()))
            )
        )
        for m in net.modules()
        if isinstance(m, torch.nn.Conv2d | torch.nn.ConvTranspose2d | torch.nn.BatchNorm2d)
    ]
    # the fused heads bypass the head modules' forward: run them separately, as arch.txt does
    with torch.inference_mode():
        net(torch.rand(1, 4, 224, 224))
        x = torch.rand(1, 16, 225, 225)
        for h in ("pos", "cos", "sin", "width"):
            getattr(net, f"{h}_output")(x)
    for hook in hooks:
        hook.remove()
    assert seen == expected


def test_dropout_only_in_training():
    torch.manual_seed(0)
    net = GRConvNet(dropout=0.5)
    x = torch.rand(1, 4, 64, 64)
    net.eval()
    with torch.no_grad():
        a, b = net(x), net(x)
    assert all(torch.equal(p, q) for p, q in zip(a, b, strict=True))
    net.train()
    with torch.no_grad():
        c = net(x)
    assert not torch.equal(a[0], c[0])


def test_in_place_relus_train():
    """The in-place ReLUs and bias-after transposed convolutions leave training intact."""
    torch.manual_seed(0)
    net = GRConvNet(bins=16).train()
    x = torch.randn(2, 4, 64, 64)
    sum(o.square().mean() for o in net(x)).backward()
    grads = [p.grad for p in net.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert net.conv6.bias.grad.abs().sum() > 0 and net.conv1.weight.grad.abs().sum() > 0
