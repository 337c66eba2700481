"""What a gate looks at: the whole RGB-D image, or an RGB-D crop around each grasp."""

from __future__ import annotations

import cv2
import numpy as np
import torch

from ecnn.data.sample import Sample
from ecnn.experts.adapters import GraspCropAdapter, rotated_crops, select_channels
from ecnn.gating.base import Gate
from ecnn.grasp import GraspBatch


def image_input(
    observation: Sample, size: int = 64, channels: np.ndarray | None = None
) -> torch.Tensor:
    """The normalised RGB-D image (depth, R, G, B) resized to ``(1, 4, size, size)``.

    ``channels`` is the observation's ``select_channels(observation, "rgbd")`` when already made.
    """
    channels = select_channels(observation, "rgbd") if channels is None else channels
    small = cv2.resize(channels.transpose(1, 2, 0), (size, size), interpolation=cv2.INTER_AREA)
    return torch.from_numpy(np.ascontiguousarray(small.transpose(2, 0, 1)))[None].float()


def crop_input(
    observation: Sample,
    grasps: GraspBatch,
    size: int = 64,
    scale: float = 1.0,
    channels: np.ndarray | None = None,
) -> torch.Tensor:
    """RGB-D crops ``(N, 4, size, size)`` centred on each grasp, its closing axis horizontal.

    ``scale`` is observation pixels per crop pixel (1: the crop covers ``size`` image pixels);
    ``channels`` as for :func:`image_input`.
    """
    grid = GraspCropAdapter(crop=size, scale=scale).sampling_grid(grasps)
    channels = select_channels(observation, "rgbd") if channels is None else channels
    return rotated_crops(channels, grid)


def gate_input(
    gate: Gate,
    observation: Sample,
    grasps: GraspBatch,
    channels: np.ndarray | None = None,
) -> torch.Tensor | None:
    """The input ``gate`` needs for these grasps (None for input-independent gates); with
    ``channels``, the observation's normalised RGB-D channels, made once for several calls."""
    if gate.input_kind == "image":
        return image_input(observation, gate.size, channels)
    if gate.input_kind == "crops":
        return crop_input(observation, grasps, gate.size, channels=channels)
    return None
