"""Safe import of published weights: GR-ConvNet v3's whole-model pickle, GG-CNN's state dicts.

The published file is ``torch.save(model)`` of ``inference.models.grconvnet3.GenerativeResnet``
in torch's legacy (non-zip) format. A plain ``torch.load`` would import the original package
and run whatever the pickle asks for; here it is read by :mod:`ecnn.experts.torchfile`,
which runs no pickle code. Before any storage is read, the pickled model must have GR-ConvNet
v3's layers with exactly our module's state-dict shapes, and its storages may hold at most the
architecture's element count plus :data:`ELEMENT_MARGIN`. NaN or infinite weights are refused;
the sha256 is that of the bytes parsed.

GG-CNN and GG-CNN2 publish ``torch.save(model.state_dict())`` files: a dict of tensors with
the published key names, read the same way and checked against the published four-head
network's keys and shapes before any storage is read.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ecnn.errors import WeightsError
from ecnn.experts.ggcnn import GGCNN
from ecnn.experts.ggcnn2 import GGCNN2
from ecnn.experts.grconvnet import GRConvNet
from ecnn.experts.registry import load_state
from ecnn.experts.torchfile import Limit, parse_torch_pickle, read_bytes
from ecnn.experts.torchpickle import PickledModule, state_dict

ELEMENT_MARGIN = 0.01
"""Storages may hold this fraction more elements than the architecture's state dict."""


@dataclass(frozen=True)
class PublishedGRConvNet:
    """The published GR-ConvNet v3 read from its pickle: weights, hyperparameters, provenance."""

    state_dict: dict[str, torch.Tensor]
    in_channels: int
    channels: int
    dropout: float
    sha256: str
    source: str

    def hyperparameters(self) -> dict[str, Any]:
        """Keyword arguments of :class:`ecnn.experts.grconvnet.GRConvNet`."""
        return {"in_channels": self.in_channels, "channels": self.channels, "dropout": self.dropout}


def _hyperparameters(model: Any, source: Path) -> dict[str, Any]:
    """GRConvNet's keyword arguments for a pickled GenerativeResnet; anything else is refused."""
    if not isinstance(model, PickledModule) or not model.qualname.endswith("GenerativeResnet"):
        found = getattr(model, "qualname", type(model).__name__)
        raise WeightsError(f"{source}: holds {found}, not a GR-ConvNet GenerativeResnet")
    parts = model.children()
    try:
        conv1 = parts["conv1"].state
        p = parts["dropout_pos"].state["p"] if model.state.get("dropout", False) else 0.0
        in_channels, channels = conv1["in_channels"], conv1["out_channels"]
    except (KeyError, AttributeError) as e:
        raise WeightsError(f"{source}: the model lacks GR-ConvNet v3's layers ({e!r})") from e
    if not all(type(c) is int and c > 0 for c in (in_channels, channels)):
        raise WeightsError(f"{source}: conv1 has {in_channels!r} -> {channels!r} channels")
    if type(p) not in (int, float) or not 0 <= p <= 1:
        raise WeightsError(f"{source}: dropout probability {p!r} is not in [0, 1]")
    return {"in_channels": in_channels, "channels": channels, "dropout": float(p)}


def _architecture_limit(source: Path) -> Limit:
    """The first-pass check: our GR-ConvNet's state-dict shapes, and its elements + margin."""

    def limit(model: Any) -> int:
        try:
            with torch.device("meta"):
                net = GRConvNet(**_hyperparameters(model, source))
        except (RuntimeError, ValueError, OverflowError) as e:
            raise WeightsError(f"{source}: no GR-ConvNet v3 of that size: {e}") from e
        load_state(net, state_dict(model), str(source))
        elements = sum(t.numel() for t in net.state_dict().values())
        return math.floor(elements * (1 + ELEMENT_MARGIN))

    return limit


def check_finite(tensors: dict[str, torch.Tensor], source: Path) -> None:
    """Raise WeightsError naming the first tensor that holds NaN or infinite weights."""
    for key, t in tensors.items():
        if t.is_floating_point() and not np.isfinite(t.numpy()).all():
            raise WeightsError(f"{source}: {key} holds NaN or infinite weights")


def read_grconvnet(path: str | Path) -> PublishedGRConvNet:
    """Read the published GR-ConvNet v3 pickle safely (see the module docstring)."""
    source = Path(path)
    data = read_bytes(source)
    model = parse_torch_pickle(data, source, _architecture_limit(source))
    tensors = state_dict(model)
    check_finite(tensors, source)
    return PublishedGRConvNet(
        state_dict=tensors,
        **_hyperparameters(model, source),
        sha256=hashlib.sha256(data).hexdigest(),
        source=source.name,
    )


def load_grconvnet(path: str | Path) -> torch.nn.Module:
    """Our GR-ConvNet v3 with the published weights (strict), in eval mode.

    ``forward`` maps a ``(B, 4, 224, 224)`` tensor (depth, then RGB) to ``(pos, cos, sin, width)``.
    """
    published = read_grconvnet(path)
    net = GRConvNet(**published.hyperparameters())
    load_state(net, published.state_dict, str(path))
    return net.eval()


STATE_DICT_NETWORKS = {"ggcnn": GGCNN, "ggcnn2": GGCNN2}
"""Networks whose authors publish state-dict files, by expert name (one depth channel)."""


@dataclass(frozen=True)
class PublishedStateDict:
    """A published state dict read safely: its tensors, network name and provenance."""

    state_dict: dict[str, torch.Tensor]
    network: str
    sha256: str
    source: str


def _state_dict_limit(network: str, source: Path) -> Limit:
    """The first-pass check: a dict of tensors with the published network's keys and shapes."""

    def limit(obj: Any) -> int:
        if not isinstance(obj, dict) or not all(
            isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in obj.items()
        ):
            raise WeightsError(f"{source}: not a state dict (a dict of named tensors)")
        with torch.device("meta"):
            net = STATE_DICT_NETWORKS[network](1, None)
        load_state(net, obj, str(source))
        elements = sum(t.numel() for t in net.state_dict().values())
        return math.floor(elements * (1 + ELEMENT_MARGIN))

    return limit


def read_state_dict(path: str | Path, network: str) -> PublishedStateDict:
    """Read a published GG-CNN or GG-CNN2 state-dict file safely (see the module docstring)."""
    if network not in STATE_DICT_NETWORKS:
        raise WeightsError(f"{path}: no published state-dict layout for {network!r}")
    source = Path(path)
    data = read_bytes(source)
    tensors = dict(parse_torch_pickle(data, source, _state_dict_limit(network, source)))
    check_finite(tensors, source)
    return PublishedStateDict(tensors, network, hashlib.sha256(data).hexdigest(), source.name)
