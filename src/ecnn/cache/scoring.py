"""Scoring scenes for the cache, in this process or on Ray workers (see :mod:`ecnn.cache`)."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from ecnn.data.sample import Sample
from ecnn.grasp import GraspBatch


class Scorer(Protocol):
    """What the cache needs of an expert."""

    name: str

    @property
    def fingerprint(self) -> str: ...

    def score(self, observation: Sample, grasps: GraspBatch) -> np.ndarray: ...


def score_scene(
    sample: Sample, experts: Sequence[Scorer]
) -> tuple[str, GraspBatch, dict[str, np.ndarray]]:
    """(scene id, labelled grasps, fingerprint -> outputs) of ``experts`` on one sample."""
    grasps, _ = sample.labelled_grasps()
    return sample.scene_id, grasps, {e.fingerprint: e.score(sample, grasps) for e in experts}


def expert_ref(expert: Any) -> tuple[str, str | None]:
    """(name, weights) that rebuild an expert elsewhere: a bundled tag, else the file path."""
    from ecnn.experts import bundled_weights

    w = expert.weights
    if w is None:
        return expert.name, None
    return expert.name, w.tag if w.tag in bundled_weights(expert.name) else str(w.file.resolve())


@functools.lru_cache(maxsize=4)
def _remote_experts(refs: tuple[tuple[str, str | None], ...]) -> list[Any]:
    from ecnn.experts import create

    return [create(name, weights=weights) for name, weights in refs]


def score_remote(
    shared: tuple[list[tuple[str, str | None]], str], index: int
) -> tuple[str, GraspBatch, dict[str, np.ndarray]]:
    """:func:`score_scene` on a Ray worker: ``shared`` is (expert refs, dataset root)."""
    from ecnn.data import open_dataset

    refs, root = shared
    return score_scene(open_dataset(root)[index], _remote_experts(tuple(refs)))
