"""Grasp datasets: the Sample type, loaders (Cornell, Jacquard, ecnn's own format), splits,
transforms and export. :func:`open_dataset` opens any of them by folder.
"""

from __future__ import annotations

import inspect
import logging
from collections import Counter
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ecnn.data.base import DatasetInfo, GraspDataset
from ecnn.data.cornell import CornellDataset
from ecnn.data.export import rectangles_of
from ecnn.data.jacquard import JacquardDataset
from ecnn.data.sample import Sample
from ecnn.data.store import MANIFEST, SceneStore
from ecnn.errors import ConfigError, DataError, FormatError

__all__ = [
    "FORMATS",
    "CornellDataset",
    "DatasetInfo",
    "GraspDataset",
    "JacquardDataset",
    "Sample",
    "SceneStore",
    "dataset_info",
    "detect_format",
    "open_dataset",
]

log = logging.getLogger(__name__)

FORMATS = {"cornell": CornellDataset, "jacquard": JacquardDataset, "ecnn": SceneStore}


def detect_format(path: str | Path) -> str:
    """The format of a dataset folder: ``manifest.json`` -> ecnn, ``pcd*r.png`` -> cornell,
    ``*_RGB.png`` -> jacquard (searched recursively); anything else raises FormatError.
    """
    root = Path(path)
    if not root.is_dir():
        raise DataError("not a folder", root)
    if (root / MANIFEST).is_file():
        return "ecnn"
    if next(root.rglob("pcd*r.png"), None) is not None:
        return "cornell"
    if next(root.rglob("*_RGB.png"), None) is not None:
        return "jacquard"
    raise FormatError(
        f"unknown dataset format: no {MANIFEST}, pcd*r.png or *_RGB.png; pass --format", root
    )


def open_dataset(path: str | Path, format: str | None = None, **options: Any) -> GraspDataset:
    """Open a dataset folder as ``format`` (``cornell``, ``jacquard`` or ``ecnn``; detected
    when None). ``options`` go to the loader, e.g. ``depth="stereo", size=300`` for Jacquard.
    """
    name = detect_format(path) if format is None else format
    if name not in FORMATS:
        raise ConfigError(f"--format: expected one of {sorted(FORMATS)}, got {name!r}")
    loader = FORMATS[name]
    try:
        inspect.signature(loader).bind(path, **options)
    except TypeError as e:
        raise ConfigError(f"options {sorted(options)} do not fit the {name} loader: {e}") from e
    return loader(path, **options)


def dataset_info(dataset: GraspDataset) -> DatasetInfo:
    """Load every sample and summarise; samples that fail to load are listed in ``errors``.

    ``image_size`` is ``[H, W]`` when all samples share it, else None; positives/negatives
    count rectangles, or SUCCESS/FAILURE grasps for samples without rectangles.
    """
    info = DatasetInfo(dataset.format, 0, 0, 0, 0, None, 0)
    sizes: Counter[tuple[int, int]] = Counter()
    objects = set()
    for k in tqdm(range(len(dataset)), desc="dataset info", unit="sample", disable=None):
        try:
            sample = dataset[k]
        except DataError as e:
            info.errors.append(str(e))
            log.warning("%s", e)
            continue
        pos, neg = rectangles_of(sample)
        info.samples += 1
        info.positives += len(pos)
        info.negatives += len(neg)
        info.skipped_rectangles += int(sample.meta.get("skipped_rectangles", 0))
        sizes[sample.shape] += 1
        objects.add(sample.object_id)
    info.objects = len(objects)
    if len(sizes) == 1:
        info.image_size = list(next(iter(sizes)))
    if isinstance(dataset, SceneStore):
        info.errors.extend(dataset.problems)
        info.completeness = dataset.check()
    return info
