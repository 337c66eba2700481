"""Experts: input adapter -> torch module -> output adapter, one quality in [0, 1] per grasp.

An expert runs in eval mode under ``torch.inference_mode`` and is deterministic. ``threads``
sets torch's intra-op thread count for the duration of each call (torch's setting is
process-wide, so experts that run side by side should do so in separate processes).

Bad input: observations whose images are missing channels or smaller than the network's crop
raise :class:`~ecnn.errors.ImageError`; grasps with a non-finite field or a centre outside the
image raise :class:`~ecnn.errors.ConfigError`; an empty batch scores to an empty array without
running the network; NaN depth is handled as the input adapter's ``invalid_depth`` says.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from collections.abc import Iterator, Sequence
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn

from ecnn.data.sample import Sample
from ecnn.errors import ConfigError
from ecnn.experts import adapters
from ecnn.experts.adapters import CHANNELS, ImageAdapter, NetworkInput, fill_invalid_depth
from ecnn.experts.angle_maps import AngleMaps, AngleReadout
from ecnn.experts.maps import GraspMaps, MapReadout
from ecnn.experts.weights import Weights
from ecnn.grasp import GraspBatch


class InputAdapter(Protocol):
    """Observations and their grasps -> the network's input tensors and a context."""

    def settings(self) -> dict[str, Any]: ...

    def __call__(
        self, observations: Sequence[Sample], grasps: Sequence[GraspBatch]
    ) -> NetworkInput: ...


class OutputAdapter(Protocol):
    """The network's outputs -> one quality array in [0, 1] per observation."""

    def settings(self) -> dict[str, Any]: ...

    def __call__(
        self,
        outputs: tuple[torch.Tensor, ...],
        network_input: NetworkInput,
        grasps: Sequence[GraspBatch],
    ) -> list[np.ndarray]: ...


@contextlib.contextmanager
def torch_threads(threads: int | None) -> Iterator[None]:
    """Run a block with torch's intra-op thread count set to ``threads`` (None: unchanged)."""
    if threads is None:
        yield
        return
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def check_grasps(observation: Sample, grasps: GraspBatch, index: int = 0) -> None:
    """Raise ConfigError unless every grasp is finite with its centre inside the image."""
    h, w = observation.depth.shape[:2]
    where = f"observation {index} ({observation.scene_id or 'unnamed'})"
    bad = ~np.isfinite(grasps.data).all(axis=1)
    if bad.any():
        raise ConfigError(f"grasps: {where} has non-finite grasps at {np.flatnonzero(bad)[:10]}")
    out = (grasps.u < -0.5) | (grasps.u > w - 0.5) | (grasps.v < -0.5) | (grasps.v > h - 0.5)
    if out.any():
        raise ConfigError(
            f"grasps: {where} has {int(out.sum())} grasps centred outside its {h}x{w} image "
            f"(first indices {np.flatnonzero(out)[:10].tolist()})"
        )


class Expert:
    """An expert: ``input_adapter`` -> ``module`` -> ``output_adapter``.

    ``name`` names the architecture, ``inputs`` is ``depth``, ``rgb`` or ``rgbd``, ``config``
    the architecture's settings; forward passes run in chunks of ``batch_size`` along the batch
    dimension on ``device``.
    """

    generative = False

    def __init__(
        self,
        name: str,
        module: nn.Module,
        input_adapter: InputAdapter,
        output_adapter: OutputAdapter,
        *,
        inputs: str,
        config: dict[str, Any] | None = None,
        device: str | torch.device = "cpu",
        threads: int | None = None,
        batch_size: int = 16,
        weights: Weights | None = None,
    ):
        if inputs not in CHANNELS:
            raise ConfigError(f"inputs must be one of {sorted(CHANNELS)}, got {inputs!r}")
        self.name, self.inputs, self.config = name, inputs, dict(config or {})
        self.input_adapter, self.output_adapter = input_adapter, output_adapter
        self.device = torch.device(device)
        self.module = module.eval().to(self.device)
        self.threads, self.batch_size, self.weights = threads, batch_size, weights

    @property
    def threads(self) -> int | None:
        """torch intra-op threads used for each call (None: leave torch's setting alone)."""
        return self._threads

    @threads.setter
    def threads(self, threads: int | None) -> None:
        if threads is not None and threads < 1:
            raise ConfigError(f"threads must be >= 1, got {threads}")
        self._threads = threads

    @property
    def parameter_count(self) -> int:
        """Number of trainable parameters of the module."""
        return sum(p.numel() for p in self.module.parameters())

    @property
    def fingerprint(self) -> str:
        """SHA-256 of the architecture name and config, the weight bytes, the adapter settings
        and the adapter code version (:data:`~ecnn.experts.adapters.ADAPTER_VERSION`)."""
        h = hashlib.sha256()
        head = {
            "adapter_version": adapters.ADAPTER_VERSION,
            "name": self.name,
            "config": self.config,
            "input_adapter": self.input_adapter.settings(),
            "output_adapter": self.output_adapter.settings(),
        }
        h.update(json.dumps(head, sort_keys=True, default=str).encode())
        for key, tensor in sorted(self.module.state_dict().items()):
            t = tensor.detach().cpu().contiguous()
            h.update(f"{key}:{t.dtype}:{tuple(t.shape)}".encode())
            h.update(t.view(-1).view(torch.uint8).numpy().tobytes())
        return h.hexdigest()

    def to(self, device: str | torch.device) -> Expert:
        """Move the module to ``device``; returns self."""
        self.device = torch.device(device)
        self.module.to(self.device)
        return self

    def forward(self, network_input: NetworkInput) -> tuple[torch.Tensor, ...]:
        """Run the module on the adapter's tensors in chunks; outputs on the CPU."""
        tensors = network_input.tensors
        n = tensors[0].shape[0]
        chunks: list[tuple[torch.Tensor, ...]] = []
        self.module.eval()
        with torch_threads(self.threads), torch.inference_mode():
            for start in range(0, n, self.batch_size):
                part = [t[start : start + self.batch_size].to(self.device) for t in tensors]
                out = self.module(*part)
                out = out if isinstance(out, tuple | list) else (out,)
                chunks.append(tuple(o.float().cpu() for o in out))
        # one chunk (an image, or up to batch_size crops): its outputs as they are, no copy
        return tuple(
            torch.cat(parts) if len(parts) > 1 else parts[0] for parts in zip(*chunks, strict=True)
        )

    def score_many(
        self, observations: Sequence[Sample], grasps: Sequence[GraspBatch]
    ) -> list[np.ndarray]:
        """Qualities ``(N_i,)`` in [0, 1] of each observation's grasps."""
        if len(observations) != len(grasps):
            raise ConfigError(f"{len(observations)} observations but {len(grasps)} grasp batches")
        for i, (o, g) in enumerate(zip(observations, grasps, strict=True)):
            check_grasps(o, g, i)
        todo = [i for i, g in enumerate(grasps) if len(g)]
        result = [np.zeros(0) for _ in grasps]
        if todo:
            scores = self._score([observations[i] for i in todo], [grasps[i] for i in todo])
            for i, s in zip(todo, scores, strict=True):
                result[i] = np.asarray(s, dtype=np.float64)
        return result

    def _score(
        self, observations: Sequence[Sample], grasps: Sequence[GraspBatch]
    ) -> list[np.ndarray]:
        network_input = self.input_adapter(observations, grasps)
        return self.output_adapter(self.forward(network_input), network_input, grasps)

    def score(self, observation: Sample, grasps: GraspBatch) -> np.ndarray:
        """Qualities ``(N,)`` in [0, 1] of one observation's grasps."""
        return self.score_many([observation], [grasps])[0]

    def __repr__(self) -> str:
        tag = self.weights.tag if self.weights is not None else "random"
        return f"{type(self).__name__}({self.name!r}, weights={tag!r}, inputs={self.inputs!r})"


class GenerativeExpert(Expert):
    """An expert whose network maps a whole image to grasp maps (GG-CNN, GR-ConvNet).

    The maps are computed once per image (:meth:`maps`) and read out for any number of grasps
    (:meth:`read_out`); :meth:`propose` returns grasps at their peaks.
    """

    generative = True
    input_adapter: ImageAdapter
    output_adapter: MapReadout | AngleReadout

    def maps_many(self, observations: Sequence[Sample]) -> list[GraspMaps | AngleMaps]:
        """Post-processed grasp maps of each observation (one forward pass per image)."""
        if not observations:
            return []
        network_input = self.input_adapter(observations, [GraspBatch.empty()] * len(observations))
        return self.output_adapter.maps(self.forward(network_input), network_input.context)

    def maps(self, observation: Sample) -> GraspMaps | AngleMaps:
        """Post-processed grasp maps of one observation."""
        return self.maps_many([observation])[0]

    def read_out(self, maps: GraspMaps | AngleMaps, grasps: GraspBatch) -> np.ndarray:
        """Qualities ``(N,)`` in [0, 1] of grasps (observation pixels) on computed maps."""
        return self.output_adapter.read(maps, grasps)

    def _score(
        self, observations: Sequence[Sample], grasps: Sequence[GraspBatch]
    ) -> list[np.ndarray]:
        maps = self.maps_many(observations)
        return [self.read_out(m, g) for m, g in zip(maps, grasps, strict=True)]

    def propose(
        self, observation: Sample, k: int, maps: GraspMaps | AngleMaps | None = None
    ) -> GraspBatch:
        """Up to ``k`` grasps at the quality map's peaks, best first, in observation pixels.

        Fewer than ``k`` come back where fewer peaks pass the read-out's threshold. Each has the
        (filled) observation depth at its centre and its read-out score as quality, by which they
        are ordered.
        """
        maps = self.maps(observation) if maps is None else maps
        grasps = self.output_adapter.peaks(maps, k)
        if len(grasps) == 0:
            return grasps
        h, w = observation.depth.shape
        depth = fill_invalid_depth(observation.depth, self.input_adapter.invalid_depth)
        rows = np.clip(np.rint(grasps.v).astype(int), 0, h - 1)
        cols = np.clip(np.rint(grasps.u).astype(int), 0, w - 1)
        grasps.data[:, 2] = depth[rows, cols]
        scored = grasps.with_quality(self.read_out(maps, grasps))
        return scored[np.argsort(-scored.quality, kind="stable")]
