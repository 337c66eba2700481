"""The angle-resolved read-out: bins, interpolation, peaks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ecnn.experts.adapters import ImageTransform
from ecnn.experts.angle_maps import AngleMaps, AngleReadout, bin_centres, bin_weights
from ecnn.grasp import GraspBatch

K = 16


def test_bin_weights_interpolate_between_the_two_nearest_centres():
    centres = bin_centres(K)
    b0, b1, t = bin_weights(centres, K)
    assert (b0 == np.arange(K)).all() and np.allclose(t, 0)
    mid = centres[3] + math.pi / K / 2
    b0, b1, t = bin_weights(np.array([mid, mid + math.pi]), K)  # a turn by pi is the same grasp
    assert (b0 == 3).all() and (b1 == 4).all() and np.allclose(t, 0.5)
    b0, b1, t = bin_weights(np.array([math.pi / 2 - 1e-3]), K)  # wraps around
    assert b0[0] == K - 1 and b1[0] == 0


def test_angle_readout_reads_the_bin_of_the_candidate():
    bins = np.zeros((K, 60, 60), np.float32)
    bins[5, 30, 30] = 0.9
    maps = AngleMaps(bins, np.full((K, 60, 60), 30.0, np.float32), ImageTransform(0, 0, 60, 60))
    readout = AngleReadout(K, radius=0)
    centres = bin_centres(K)
    g = GraspBatch.create(
        [30, 30, 30], [30, 30, 30], 0.5, 30, [centres[5], centres[9], centres[5] + math.pi / K / 2]
    )
    q = readout.read(maps, g)
    assert q[0] == pytest.approx(0.9) and q[1] == 0 and q[2] == pytest.approx(0.45)
    top = readout.peaks(maps, 1)
    assert len(top) == 1 and abs(top.angle[0] - centres[5]) < 1e-6 and top.u[0] == 30


def test_maps_are_the_smoothed_sigmoid_and_leave_the_outputs_alone():
    """Post-processing in place on its own copy: the same maps as the plain formula, and the
    network's (channels-last) outputs untouched."""
    import torch

    from ecnn.experts.maps import gaussian

    rng = np.random.default_rng(0)
    out = torch.from_numpy(rng.normal(0, 3, (1, 32, 40, 40)).astype(np.float32))
    out = out.contiguous(memory_format=torch.channels_last)
    before = out.clone()
    readout = AngleReadout(bins=16)
    t = ImageTransform(0, 0, 40, 40)
    maps = readout.maps((out[:, :16], out[:, 16:]), [t])[0]
    assert torch.equal(out, before)
    logits, widths = out[0, :16].numpy(), out[0, 16:].numpy()
    sigmoid = torch.sigmoid(out[0, :16]).numpy()  # torch's, within an ulp of the formula
    assert np.allclose(sigmoid, 1.0 / (1.0 + np.exp(-logits)), rtol=0, atol=1e-6)
    q = gaussian(np.ascontiguousarray(sigmoid.transpose(1, 2, 0)), 2.0)
    w = gaussian(np.ascontiguousarray(widths.transpose(1, 2, 0)), 1.0)
    assert np.array_equal(maps.bins, np.clip(q.transpose(2, 0, 1), 0.0, 1.0))
    assert np.array_equal(maps.widths, np.maximum(w.transpose(2, 0, 1) * 150.0, 1.0))
    assert maps.bins.dtype == maps.widths.dtype == np.float32


@pytest.mark.parametrize("pixel_major", [False, True])
def test_quality_is_the_best_bin_of_each_pixel(pixel_major):
    rng = np.random.default_rng(2)
    bins = rng.random((16, 30, 30)).astype(np.float32)
    if pixel_major:  # the layout post-processing gives: bins innermost in memory
        bins = np.ascontiguousarray(bins.transpose(1, 2, 0)).transpose(2, 0, 1)
    before = bins.copy()
    maps = AngleMaps(bins, np.ones_like(bins), ImageTransform(0, 0, 30, 30))
    assert np.array_equal(maps.quality, bins.max(axis=0))
    assert np.array_equal(maps.quality, np.take_along_axis(bins, maps.best_bin[None], 0)[0])
    assert np.array_equal(maps.bins, before)  # not modified
