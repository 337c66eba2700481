"""Training examples of the experts, made from dataset samples as the experts' adapters see them.

Every example is a pure function of ``(seed, epoch, index)``: augmentation draws from
``np.random.default_rng([seed, epoch, index])``. A run resumed at an epoch, or sharded over
several processes, therefore sees exactly the examples an uninterrupted single run sees.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from ecnn.data.base import GraspDataset
from ecnn.data.export import rectangles_of
from ecnn.data.sample import SUCCESS, Sample
from ecnn.data.transforms import augment, crop
from ecnn.errors import ConfigError, DataError
from ecnn.experts.adapters import GraspCropAdapter, fill_invalid_depth, select_channels
from ecnn.grasp import GraspBatch
from ecnn.sim.analytic import ROBUST_THRESHOLD
from ecnn.train.targets import grasp_maps

LABELS = ("analytic", "physics")


@dataclass(frozen=True)
class MapExample:
    """One generative training example: network image, target maps, true grasps (network px)."""

    image: np.ndarray
    maps: np.ndarray
    truth: GraspBatch


class MapExamples:
    """Images and GG-CNN target maps of the samples ``indices`` of ``dataset``.

    ``inputs`` is ``depth``, ``rgb`` or ``rgbd``; the sample's centred square of side ``crop``
    (default its shorter side, as :class:`~ecnn.experts.adapters.ImageAdapter`) is resized to
    ``size``, then normalised. With
    ``augment_views``, each epoch sees a random quarter turn and zoom (GG-CNN's augmentation).
    """

    def __init__(
        self,
        dataset: GraspDataset,
        indices: Sequence[int],
        inputs: str,
        size: int,
        seed: int = 0,
        augment_views: bool = True,
        crop: int | None = None,
    ):
        self.dataset, self.indices = dataset, list(indices)
        self.inputs, self.size, self.seed, self.augment_views = inputs, size, seed, augment_views
        self.crop = crop

    def __len__(self) -> int:
        return len(self.indices)

    def example(self, position: int, epoch: int = 0) -> MapExample:
        """The example at ``position`` for ``epoch`` (augmented when so configured)."""
        index = self.indices[position]
        sample = self.dataset[index]
        h, w = sample.shape
        view = crop(sample, self.size, centre="image", crop_size=self.crop or min(h, w))
        if self.augment_views:
            view = augment(view, np.random.default_rng([self.seed, epoch, index]))
        positives, _ = rectangles_of(view)
        image = select_channels(view, self.inputs)
        return MapExample(
            image,
            grasp_maps(positives, (self.size, self.size)),
            GraspBatch.from_rectangles(positives),
        )

    def batch(self, positions: Sequence[int], epoch: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Stacked images ``(B, C, S, S)`` and target maps ``(B, 4, S, S)``."""
        return self.stack([self.example(p, epoch) for p in positions])

    @staticmethod
    def stack(examples: Sequence[MapExample]) -> tuple[torch.Tensor, torch.Tensor]:
        """Images and target maps of ``examples`` as batch tensors."""
        images = torch.from_numpy(np.stack([e.image for e in examples]))
        return images, torch.from_numpy(np.stack([e.maps for e in examples]))


def grasp_labels(sample: Sample, label: str, threshold: float) -> tuple[GraspBatch, np.ndarray]:
    """A sample's grasps and 0/1 labels in the ``analytic`` or the ``physics`` label domain.

    ``analytic``: ``grasp_info["analytic"] > threshold`` over all candidates; ``physics``: the
    simulated outcomes (invalid trials left out), or the rectangles of a Cornell/Jacquard image.
    """
    if label == "physics":
        grasps, labels = sample.labelled_grasps()
        return grasps, (labels == SUCCESS).astype(np.int64)
    if label != "analytic":
        raise ConfigError(f"--label: expected one of {LABELS}, got {label!r}")
    if sample.grasps is None or "analytic" not in sample.grasp_info:
        raise DataError(f"scene {sample.scene_id!r} has no analytic grasp quality to learn from")
    analytic = np.asarray(sample.grasp_info["analytic"], dtype=np.float64)
    return sample.grasps, (analytic > threshold).astype(np.int64)


class CropExamples:
    """GQ-CNN examples: one aligned depth crop, gripper depth and label per grasp, in memory.

    Crops are taken once (unnormalised); :attr:`adapter` carries the training set's mean and
    standard deviation, as the expert applies them. Augmentation turns a crop by 180 degrees
    or mirrors it across the grasp axis; both leave a parallel-jaw grasp unchanged.
    """

    def __init__(
        self,
        dataset: GraspDataset,
        indices: Sequence[int],
        label: str,
        threshold: float = ROBUST_THRESHOLD,
        crop_size: int = 96,
        seed: int = 0,
        augment_views: bool = True,
        adapter: GraspCropAdapter | None = None,
    ):
        raw = GraspCropAdapter(crop=crop_size)
        crops, poses, labels = [], [], []
        for index in indices:
            sample = dataset[index]
            grasps, y = grasp_labels(sample, label, threshold)
            if len(grasps) == 0:
                continue
            depth = fill_invalid_depth(sample.depth, "inpaint", sample.scene_id)
            crops.append(raw.crops(depth, grasps))
            poses.append(torch.from_numpy(grasps.depth[:, None].astype(np.float32)))
            labels.append(torch.from_numpy(y))
        if not crops:
            raise DataError("no labelled grasps to train GQ-CNN on", getattr(dataset, "root", None))
        self.crops, self.poses = torch.cat(crops), torch.cat(poses)
        self.labels = torch.cat(labels)
        self.seed, self.augment_views = seed, augment_views
        self.adapter = adapter or GraspCropAdapter(
            crop=crop_size,
            image_mean=float(self.crops.mean()),
            image_std=float(self.crops.std().clamp_min(1e-6)),
            pose_mean=float(self.poses.mean()),
            pose_std=float(self.poses.std().clamp_min(1e-6)) if len(self.poses) > 1 else 1.0,
        )

    def __len__(self) -> int:
        return len(self.labels)

    def batch(
        self, positions: Sequence[int], epoch: int
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Normalised crops ``(B, 1, S, S)``, poses ``(B, 1)`` and labels ``(B,)``."""
        idx = torch.as_tensor(list(positions), dtype=torch.long)
        a = self.adapter
        crops = (self.crops[idx] - a.image_mean) / a.image_std
        if self.augment_views:
            for row, position in enumerate(positions):
                flip = np.random.default_rng([self.seed, epoch, position]).integers(0, 3)
                if flip == 1:
                    crops[row] = torch.rot90(crops[row], 2, dims=(1, 2))
                elif flip == 2:
                    crops[row] = torch.flip(crops[row], dims=(1,))
        poses = (self.poses[idx] - a.pose_mean) / a.pose_std
        return crops, poses, self.labels[idx]
