"""Angle-resolved targets, their augmentation and the angle-resolved read-out agree."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ecnn.data.store import SceneStore, SceneWriter
from ecnn.data.transforms import augment
from ecnn.experts.angle_maps import bin_centres, bin_weights
from ecnn.grasp import GraspBatch
from ecnn.train.angle_examples import AngleExamples
from ecnn.train.losses import example_losses
from ecnn.train.targets import BACKGROUND_WEIGHT, angle_targets, grasp_maps

from conftest import make_scene

K = 16


def test_a_success_and_a_failure_at_one_pixel_land_in_their_own_bins():
    grasps = GraspBatch.create([50, 50], [50, 50], 0.5, 30, [bin_centres(K)[2], bin_centres(K)[10]])
    t = angle_targets(grasps, np.array([True, False]), (100, 100), K)
    label, weight = t[:K, 50, 50], t[K : 2 * K, 50, 50] / 255
    assert label[2] == 1 and label.sum() == 1
    assert weight[2] == pytest.approx(1) and weight[10] == pytest.approx(1)
    assert (weight[[b for b in range(K) if b not in (2, 10)]] == 0).all()  # unknown bins
    assert t[2 * K + 2, 50, 50] == 30  # the success's width, pixels
    assert t[K, 5, 5] == round(255 * BACKGROUND_WEIGHT)  # background: a failure, lightly


def test_an_ambiguous_pixel_gets_no_regressed_angle_loss():
    a = GraspBatch.create([50], [50], 0.5, 30, [0.0]).rectangles()
    b = GraspBatch.create([50], [50], 0.5, 30, [math.pi / 2]).rectangles()
    c = GraspBatch.create([50], [50], 0.5, 30, [0.2]).rectangles()
    assert grasp_maps(np.concatenate([a, b]), (100, 100))[4, 50, 50] == 0  # 90 degrees apart
    assert grasp_maps(np.concatenate([a, c]), (100, 100))[4, 50, 50] == 1  # 11 degrees apart
    assert grasp_maps(np.concatenate([a, b]), (100, 100))[0, 50, 50] == 1  # still a success


@pytest.fixture
def store(tmp_path):
    sample = make_scene(size=80, n_grasps=12, seed=3)
    with SceneWriter(tmp_path / "d") as w:
        w.write(sample)
    return SceneStore(tmp_path / "d")


def test_augmented_targets_equal_the_targets_of_the_augmented_scene(store):
    """Warping the stored targets (quarter turn = a roll of K/2 bins, zoom = wider) gives the
    targets drawn from the scene warped by the same draws of ``augment``."""
    examples = AngleExamples(store, [0], "depth", 80, K, seed=5, augment_views=True)
    plain = AngleExamples(store, [0], "depth", 80, K, augment_views=False)
    for epoch in range(4):
        _, targets = examples.example(0, epoch)
        view = plain._make_view(store[0])
        rng = np.random.default_rng([5, epoch, 0])
        sample = store[0].replace(
            positives=view.truth.rectangles(), negatives=view.failures.rectangles()
        )
        moved = augment(sample.replace(grasps=None, labels=None), rng, zoom=(0.5, 1.0))
        truth = GraspBatch.from_rectangles(moved.rectangles("positives"))
        inside = (truth.u > 5) & (truth.u < 75) & (truth.v > 5) & (truth.v < 75)
        for g in truth[inside]:
            b0, b1, t = bin_weights(np.array([g.angle]), K)
            best = b0[0] if t[0] < 0.5 else b1[0]
            r, c = round(g.v), round(g.u)
            assert targets[best, r, c] == 1, (epoch, g)


def test_bins_loss_prefers_the_labelled_bin():
    target = torch.zeros(1, 3 * K, 8, 8)
    target[:, 3] = 1.0  # success in bin 3 everywhere
    target[:, K + 3] = 1.0  # weighted
    target[:, 2 * K + 3] = 0.2
    good = torch.full((1, K, 8, 8), -3.0)
    good[:, 3] = 3.0
    bad = -good
    widths = torch.full((1, K, 8, 8), 0.2)
    low = example_losses("bins", (good, widths), target)
    high = example_losses("bins", (bad, widths), target)
    assert low.item() < 0.1 < high.item()
