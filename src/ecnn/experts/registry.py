"""The expert registry: ``create(name, weights=...)``, bundled weights and their model cards.

Bundled weights live in ``ecnn/weights/<name>-<tag>.safetensors`` with a JSON model card
``<name>-<tag>.json`` beside them. A card may hold ``options``: the keyword arguments the
expert was trained with (architecture width, adapter statistics...); :func:`create` passes them
to the factory, and the caller's own keyword arguments override them.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import safetensors
import safetensors.torch
import torch
from torch import nn

from ecnn.errors import ConfigError, WeightsError
from ecnn.experts.adapters import CHANNELS, GraspCropAdapter, ImageAdapter, SoftmaxReadout
from ecnn.experts.angle_maps import AngleReadout
from ecnn.experts.base import Expert, GenerativeExpert
from ecnn.experts.ggcnn import GGCNN
from ecnn.experts.ggcnn2 import GGCNN2
from ecnn.experts.gqcnn import GQCNN
from ecnn.experts.grconvnet import GRConvNet
from ecnn.experts.heads import ANGLE_BINS, head_keys
from ecnn.experts.maps import MapReadout
from ecnn.experts.weights import Weights
from ecnn.fileio import atomic_path, write_json

WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"
DEFAULT_WEIGHTS = "sim-v3"
"""The tag of the bundled weights the command line uses unless told otherwise."""
INIT_SEED = 0
"""Seed of the random initialisation used by ``create(name, weights=None)``."""

Factory = Callable[..., Expert]


@dataclass(frozen=True)
class ExpertSpec:
    """A registered expert: its name, input kind, factory and a one-line description."""

    name: str
    inputs: str
    factory: Factory
    description: str = ""


_REGISTRY: dict[str, ExpertSpec] = {}


def register(
    name: str, factory: Factory, *, inputs: str, description: str = "", replace: bool = False
) -> ExpertSpec:
    """Register ``factory(**options) -> Expert`` under ``name`` (random init, CPU)."""
    if inputs not in CHANNELS:
        raise ConfigError(f"inputs must be one of {sorted(CHANNELS)}, got {inputs!r}")
    if name in _REGISTRY and not replace:
        raise ConfigError(f"expert {name!r} is already registered (pass replace=True)")
    spec = ExpertSpec(name, inputs, factory, description)
    _REGISTRY[name] = spec
    return spec


def unregister(name: str) -> None:
    """Remove a registered expert."""
    _REGISTRY.pop(name, None)


def available() -> list[str]:
    """Registered expert names, sorted."""
    return sorted(_REGISTRY)


def spec(name: str) -> ExpertSpec:
    """The registration of ``name``; an unknown name raises ConfigError listing the known."""
    if name not in _REGISTRY:
        raise ConfigError(f"unknown expert {name!r}; known: {available()}")
    return _REGISTRY[name]


def bundled_weights(name: str, directory: Path | None = None) -> dict[str, Weights]:
    """Bundled weights of expert ``name`` by tag (files ``<name>-<tag>.safetensors`` in
    ``directory``, default :data:`WEIGHTS_DIR`)."""
    directory = WEIGHTS_DIR if directory is None else directory
    longer = [n for n in _REGISTRY if n != name and n.startswith(name + "-")]
    found = {}
    for f in sorted(directory.glob(f"{name}-*.safetensors")):
        if any(f.stem.startswith(n + "-") for n in longer):
            continue
        found[f.stem[len(name) + 1 :]] = Weights.from_file(f, tag=f.stem[len(name) + 1 :])
    return found


def resolve_weights(name: str, weights: str | Path | Weights | None) -> Weights | None:
    """A Weights record from a record, a bundled tag or a path (None stays None)."""
    if weights is None or isinstance(weights, Weights):
        return weights
    text = str(weights)
    if isinstance(weights, Path) or os.sep in text or text.endswith(".safetensors"):
        return Weights.from_file(weights)
    bundled = bundled_weights(name)
    if text not in bundled:
        raise WeightsError(
            f"expert {name!r} has no bundled weights {text!r}; available: {sorted(bundled)}"
        )
    return bundled[text]


def load_state(module: nn.Module, tensors: Mapping[str, torch.Tensor], source: str = "") -> None:
    """Load a state dict strictly; mismatches raise WeightsError naming the keys and shapes."""
    own = module.state_dict()
    missing = sorted(set(own) - set(tensors))
    unexpected = sorted(set(tensors) - set(own))
    shapes = [
        f"{k}: file {tuple(tensors[k].shape)} vs model {tuple(own[k].shape)}"
        for k in sorted(set(own) & set(tensors))
        if tuple(tensors[k].shape) != tuple(own[k].shape)
    ]
    if missing or unexpected or shapes:
        parts = [f"weights do not fit {type(module).__name__}"]
        for label, items in (("missing", missing), ("unexpected", unexpected), ("shape", shapes)):
            if items:
                more = f" (+{len(items) - 10} more)" if len(items) > 10 else ""
                parts.append(f"{label}: {', '.join(items[:10])}{more}")
        raise WeightsError(f"{source}: " * bool(source) + "; ".join(parts))
    module.load_state_dict(dict(tensors), strict=True)


def load_trunk(
    module: nn.Module, tensors: Mapping[str, torch.Tensor], source: str = ""
) -> list[str]:
    """Load ``tensors`` into ``module``: all of them when the heads match, else the trunk only
    (e.g. published four-head weights under a new angle-resolved head). Returns the keys left
    at their initial values; any other mismatch raises WeightsError naming the keys."""
    own = module.state_dict()
    if head_keys(own) == head_keys(tensors):
        load_state(module, tensors, source)
        return []
    trunk = {k: v for k, v in tensors.items() if k not in head_keys(tensors)}
    new = sorted(head_keys(own))
    load_state(module, {**trunk, **{k: own[k] for k in new}}, source)
    return new


def save_weights(expert: Expert, path: str | Path, card: dict[str, Any] | None = None) -> Weights:
    """Write the expert's state dict as safetensors plus its model card (``sha256`` filled in).

    The card should hold ``tag`` and ``options`` (the keyword arguments :func:`create` needs
    to rebuild the expert), besides training facts (command, seed, data, metrics).
    """
    p = Path(path)
    if p.suffix != ".safetensors":
        raise ConfigError(f"weights file must end in .safetensors, got {p}")
    state = {k: v.detach().cpu().contiguous() for k, v in expert.module.state_dict().items()}
    with atomic_path(p) as tmp:
        safetensors.torch.save_file(state, str(tmp))
    digest = hashlib.sha256(p.read_bytes()).hexdigest()
    full = {"expert": expert.name, "tag": p.stem, **(card or {}), "sha256": digest}
    write_json(p.with_suffix(".json"), full)
    return Weights(full["tag"], p, digest, full)


def create(
    name: str,
    weights: str | Path | Weights | None = None,
    device: str | torch.device = "cpu",
    threads: int | None = None,
    **options: Any,
) -> Expert:
    """Build a registered expert.

    ``weights``: None (random init with seed :data:`INIT_SEED`), a bundled tag, a path to a
    ``.safetensors`` file, or a :class:`Weights` record. ``options`` go to the factory on top of
    the model card's ``options``.
    """
    s = spec(name)
    record = resolve_weights(name, weights)
    merged = {**(record.card.get("options", {}) if record else {}), **options}
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(INIT_SEED)
        try:
            expert = s.factory(**merged)
        except TypeError as e:
            raise ConfigError(f"expert {name!r}: bad options {sorted(merged)}: {e}") from e
    if record is not None:
        load_state(expert.module, record.tensors(), str(record.file))
    expert.weights, expert.threads = record, threads
    return expert.to(device)


# --- the four experts ---------------------------------------------------------------------


def _platt(calibration: Sequence[float] | None) -> tuple[float, float] | None:
    return None if calibration is None else (float(calibration[0]), float(calibration[1]))


def _generative(
    name: str,
    network: nn.Module,
    inputs: str,
    size: int,
    crop: int | None,
    invalid_depth: str,
    roi: float | None,
    calibration: Sequence[float] | None,
    config: dict[str, Any],
) -> Expert:
    bins = config.get("bins")
    readout = (
        MapReadout(calibration=_platt(calibration))
        if bins is None
        else AngleReadout(bins, calibration=_platt(calibration))
    )
    return GenerativeExpert(
        name,
        network,
        ImageAdapter(inputs, size, crop, invalid_depth, roi),
        readout,
        inputs=inputs,
        config=config,
    )


def _config(arch: str, in_channels: int, bins: int | None, **more: Any) -> dict[str, Any]:
    """An architecture's config; four-head networks keep the key set they had before ``bins``
    existed (so their fingerprints, and caches made with them, stay valid)."""
    head = {} if bins is None else {"bins": bins}
    return {"arch": arch, "in_channels": in_channels, **more, **head}


def _depth_network(name: str, network: type[nn.Module]) -> Factory:
    """The factory of a GG-CNN-family expert on depth (``ggcnn``, ``ggcnn2``)."""

    def factory(
        crop: int | None = None,
        invalid_depth: str = "inpaint",
        roi: float | None = None,
        calibration: Sequence[float] | None = None,
        bins: int | None = ANGLE_BINS,
    ) -> Expert:
        config = _config(name, 1, bins)
        net = network(1, bins)
        return _generative(name, net, "depth", 300, crop, invalid_depth, roi, calibration, config)

    return factory


def _ggcnn_rgb(
    crop: int | None = None,
    roi: float | None = None,
    calibration: Sequence[float] | None = None,
    bins: int | None = ANGLE_BINS,
) -> Expert:
    config = _config("ggcnn", 3, bins)
    net = GGCNN(3, bins)
    return _generative("ggcnn-rgb", net, "rgb", 300, crop, "inpaint", roi, calibration, config)


def _grconvnet(
    channels: int = 16,
    dropout: float = 0.0,
    crop: int | None = None,
    invalid_depth: str = "inpaint",
    roi: float | None = None,
    calibration: Sequence[float] | None = None,
    bins: int | None = ANGLE_BINS,
) -> Expert:
    config = _config("grconvnet3", 4, bins, channels=channels, dropout=dropout)
    net = GRConvNet(4, channels, dropout, bins)
    return _generative("grconvnet", net, "rgbd", 224, crop, invalid_depth, roi, calibration, config)


def _gqcnn(crop: int = 96, calibration: Sequence[float] | None = None, **adapter: Any) -> Expert:
    return Expert(
        "gqcnn",
        GQCNN(crop),
        GraspCropAdapter(crop, **adapter),
        SoftmaxReadout(_platt(calibration)),
        inputs="depth",
        config={"arch": "gqcnn-4.0-pj", "crop": crop},
        batch_size=256,
    )


register(
    "ggcnn",
    _depth_network("ggcnn", GGCNN),
    inputs="depth",
    description="GG-CNN on depth (Morrison et al. 2018)",
)
register(
    "ggcnn2",
    _depth_network("ggcnn2", GGCNN2),
    inputs="depth",
    description="GG-CNN2 on depth (Morrison et al. 2019)",
)
register("ggcnn-rgb", _ggcnn_rgb, inputs="rgb", description="GG-CNN on RGB")
register("gqcnn", _gqcnn, inputs="depth", description="GQ-CNN 4.0-PJ-style grasp classifier")
register("grconvnet", _grconvnet, inputs="rgbd", description="GR-ConvNet v3 on RGB-D (2020)")
