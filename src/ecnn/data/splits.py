"""Train/test splits of a dataset as index lists: image-wise, object-wise and k-fold.

All splits are deterministic: the same arguments give the same lists. Shuffles use
``np.random.default_rng(seed)``. Index lists are sorted within each part.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from ecnn.data.base import GraspDataset
from ecnn.errors import ConfigError

KINDS = ("image", "object")


class Split(NamedTuple):
    """Sample indices of the training and the test part."""

    train: list[int]
    test: list[int]


def _check_fraction(train_fraction: float) -> None:
    if not 0.0 < train_fraction < 1.0:
        raise ConfigError(f"train_fraction: must be in (0, 1), got {train_fraction}")


def _cut(count: int, train_fraction: float) -> int:
    """How many of ``count`` units go to training: at least one each side when count >= 2."""
    return int(np.clip(round(train_fraction * count), min(1, count - 1), max(count - 1, 0)))


def _groups(object_ids: Sequence[str]) -> list[list[int]]:
    """Sample indices per object, objects in order of first appearance."""
    groups: dict[str, list[int]] = {}
    for i, obj in enumerate(object_ids):
        groups.setdefault(str(obj), []).append(i)
    return list(groups.values())


def _from_groups(groups: list[list[int]], train: Sequence[int]) -> Split:
    chosen = set(train)
    tr = sorted(i for g, idx in enumerate(groups) if g in chosen for i in idx)
    te = sorted(i for g, idx in enumerate(groups) if g not in chosen for i in idx)
    return Split(tr, te)


def image_wise(n: int, train_fraction: float = 0.9, seed: int = 0) -> Split:
    """Shuffle the ``n`` samples with ``seed`` and cut them at ``train_fraction``."""
    _check_fraction(train_fraction)
    order = np.random.default_rng(seed).permutation(n)
    k = _cut(n, train_fraction)
    return Split(sorted(order[:k].tolist()), sorted(order[k:].tolist()))


def object_wise(
    object_ids: Sequence[str], train_fraction: float = 0.9, seed: int | None = None
) -> Split:
    """Split by object so no object is in both parts.

    Objects are taken in order of first appearance (``seed=None``: the sequential split used
    for Cornell) or shuffled with ``seed``; the first ``train_fraction`` of them train.
    """
    _check_fraction(train_fraction)
    groups = _groups(object_ids)
    order = np.arange(len(groups))
    if seed is not None:
        order = np.random.default_rng(seed).permutation(len(groups))
    return _from_groups(groups, order[: _cut(len(groups), train_fraction)].tolist())


def k_fold(
    n: int, k: int = 5, seed: int = 0, object_ids: Sequence[str] | None = None
) -> list[Split]:
    """``k`` splits whose test parts partition the samples (or, given ``object_ids``, the
    objects) after a seeded shuffle; fold sizes differ by at most one unit.
    """
    if object_ids is not None and len(object_ids) != n:
        raise ConfigError(f"object_ids: {len(object_ids)} ids for {n} samples")
    groups = [[i] for i in range(n)] if object_ids is None else _groups(object_ids)
    if not 2 <= k <= len(groups):
        raise ConfigError(f"k: need 2 <= k <= {len(groups)} units to split, got {k}")
    order = np.random.default_rng(seed).permutation(len(groups))
    folds = np.array_split(order, k)
    return [
        _from_groups(groups, [g for j, f in enumerate(folds) if j != fold for g in f.tolist()])
        for fold in range(k)
    ]


def split_dataset(
    dataset: GraspDataset, kind: str = "image", train_fraction: float = 0.9, seed: int | None = 0
) -> Split:
    """An ``"image"``-wise or ``"object"``-wise split of ``dataset`` (see the functions above).

    For ``"object"``, ``seed=None`` keeps the dataset order (Cornell's sequential split).
    """
    if kind == "image":
        return image_wise(len(dataset), train_fraction, 0 if seed is None else seed)
    if kind == "object":
        return object_wise(dataset.object_ids, train_fraction, seed)
    raise ConfigError(f"split kind: expected one of {KINDS}, got {kind!r}")
