"""Crops, resizes and augmentations move images, grasps, rectangles and the camera together."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ecnn.camera import Camera
from ecnn.data.sample import Sample
from ecnn.data.transforms import (
    augment,
    crop,
    foreground,
    foreground_window,
    resize,
    rotation_zoom_matrix,
    warp,
)
from ecnn.errors import ConfigError
from ecnn.grasp import GraspBatch

from conftest import make_scene


def scene_with_marks(size=96, seed=0):
    """A scene whose depth has a distinct square at each grasp centre."""
    s = make_scene(seed=seed, size=size, n_grasps=4)
    grasps = GraspBatch.create(
        [30.0, 60.0, 45.0, 70.0], [40.0, 30.0, 60.0, 70.0], 0.57, [12, 8, 16, 10], [0.3, -1, 1.2, 0]
    )
    depth = np.full((size, size), 0.6, np.float32)
    for k, (u, v) in enumerate(zip(grasps.u, grasps.v, strict=True)):
        depth[int(v) - 2 : int(v) + 3, int(u) - 2 : int(u) + 3] = 0.50 + 0.01 * k
    return s.replace(
        depth=depth, grasps=grasps, positives=grasps.rectangles()[:2],
        negatives=grasps.rectangles()[2:], camera=Camera.overhead(size=size),
    )  # fmt: skip


def with_ids(s):
    return s.replace(grasp_info={"id": np.arange(len(s.grasps), dtype=float)})


def test_crop_without_scaling_is_a_window():
    s = with_ids(scene_with_marks())
    c = crop(s, size=48, centre="image")
    left, top = c.meta["transforms"][-1]["left"], c.meta["transforms"][-1]["top"]
    assert (left, top) == (24, 24) and c.shape == (48, 48)
    assert np.array_equal(c.rgb, s.rgb[24:72, 24:72])
    assert np.array_equal(c.depth, s.depth[24:72, 24:72])
    keep = (s.grasps.u >= 24) & (s.grasps.u < 72) & (s.grasps.v >= 24) & (s.grasps.v < 72)
    np.testing.assert_allclose(c.grasps.u, s.grasps.u[keep] - 24)
    np.testing.assert_allclose(c.grasps.width, s.grasps.width[keep])
    assert c.meta["transforms"][-1]["dropped"]["grasps"] == int((~keep).sum())
    assert len(c.labels) == len(c.grasps) == len(c.grasp_info["id"])
    assert c.camera.width == 48 and c.camera.height == 48


@pytest.mark.parametrize("op", ["crop-resize", "resize", "quarter", "rotate-zoom"])
def test_labels_and_camera_follow_the_image(op):
    s = with_ids(scene_with_marks())
    if op == "crop-resize":
        t = crop(s, size=40, centre="image", crop_size=80)
    elif op == "resize":
        t = resize(s, 48)
    elif op == "quarter":
        t = warp(s, rotation_zoom_matrix(s.shape, math.pi / 2))
    else:
        t = warp(s, rotation_zoom_matrix(s.shape, 0.4, 0.8))
    assert len(t.grasps) >= 2
    ids = t.grasp_info["id"].astype(int)
    for k, (u, v) in zip(ids, zip(t.grasps.u, t.grasps.v, strict=True), strict=True):
        assert abs(t.depth[round(v), round(u)] - (0.50 + 0.01 * k)) < 2e-3
    np.testing.assert_allclose(
        GraspBatch.from_rectangles(t.positives).data[:, [0, 1, 3, 6]],
        t.grasps[ids < 2].data[:, [0, 1, 3, 6]], atol=1e-9,
    )  # fmt: skip
    old = s.camera.to_world(s.grasps[ids])
    new = t.camera.to_world(t.grasps)
    for a, b in zip(old, new, strict=True):
        np.testing.assert_allclose(a.position, b.position, atol=1e-6)
        assert abs(math.remainder(a.yaw - b.yaw, math.pi)) < 1e-6
        assert abs(a.opening - b.opening) < 1e-6


def test_four_quarter_turns_give_back_the_sample():
    s = scene_with_marks()
    t = s
    for _ in range(4):
        t = warp(t, rotation_zoom_matrix(t.shape, math.pi / 2))
    assert np.array_equal(t.rgb, s.rgb) and np.array_equal(t.depth, s.depth)
    assert np.array_equal(t.mask, s.mask)
    np.testing.assert_allclose(t.grasps.data, s.grasps.data, atol=1e-9)
    np.testing.assert_allclose(t.positives, s.positives, atol=1e-9)
    np.testing.assert_allclose(t.camera.extrinsics, s.camera.extrinsics, atol=1e-12)
    assert len(t.meta["transforms"]) == 4


def test_mask_centre_and_label_centre_needs_training():
    s = scene_with_marks()
    mask = np.zeros(s.shape, bool)
    mask[10:20, 60:80] = True
    s = s.replace(mask=mask)
    c = crop(s, size=32, centre="mask")
    rows, cols = np.nonzero(c.mask)
    assert abs(rows.mean() - 15.5) <= 1 and abs(cols.mean() - 15.5) <= 1
    assert c.meta["transforms"][-1]["top"] == 0  # window kept inside the image
    with pytest.raises(ConfigError, match="training=True"):
        crop(s, size=32, centre="labels")
    t = crop(s, size=32, centre="labels", training=True)
    centre = GraspBatch.from_rectangles(t.positives)
    assert abs(np.mean(t.positives[..., 0]) - 15.5) <= 1 and len(centre) == 2
    with pytest.raises(ConfigError, match="no object mask"):
        crop(s.replace(mask=None), size=32, centre="mask")
    with pytest.raises(ConfigError, match="centre"):
        crop(s, size=32, centre="grasp")
    with pytest.raises(ConfigError, match="do not fit"):
        crop(s, size=32, crop_size=200)


def test_augment_is_seeded_and_keeps_labels_consistent():
    s = with_ids(scene_with_marks())
    a = augment(s, np.random.default_rng(3))
    b = augment(s, np.random.default_rng(3))
    c = augment(s, np.random.default_rng(4), rotation="any", zoom=(0.6, 0.9))
    assert np.array_equal(a.rgb, b.rgb) and a.grasps == b.grasps
    assert not np.array_equal(a.depth, c.depth)
    assert a.shape == s.shape and (a.depth > 0).all() and (c.depth > 0).all()
    for t in (a, c):
        ids = t.grasp_info["id"].astype(int)
        for k, (u, v) in zip(ids, zip(t.grasps.u, t.grasps.v, strict=True), strict=True):
            assert abs(t.depth[round(v), round(u)] - (0.50 + 0.01 * k)) < 2e-3
    with pytest.raises(ConfigError):
        augment(s, np.random.default_rng(0), rotation="half")


def _table_with_box(h: int = 240, w: int = 320) -> np.ndarray:
    """A slightly tilted table at about 0.6 m with a 5 cm tall 40 x 30 px box at (200, 90)."""
    rows, cols = np.mgrid[0:h, 0:w]
    depth = (0.6 + 0.0002 * cols + 0.0001 * rows).astype(np.float32)
    depth[75:105, 180:220] -= 0.05
    return depth


def test_foreground_window_frames_what_stands_on_the_table():
    depth = _table_with_box()
    mask = foreground(depth)
    assert mask[80:100, 185:215].all() and mask.sum() < 40 * 30 * 1.05
    cu, cv, side = foreground_window(depth, fraction=0.4, min_side=64)
    assert abs(cu - 199.5) < 2 and abs(cv - 89.5) < 2
    assert abs(side - 40 / 0.4) <= 3
    depth[0:10, 0:10] = 0.0  # holes are no readings, not foreground
    assert not foreground(depth)[0:10, 0:10].any()
    flat = np.full((50, 60), 0.7, np.float32)
    assert foreground_window(flat) == (29.5, 24.5, 50)  # nothing on the table: centred square


def test_roi_crop_magnifies_the_object():
    depth = _table_with_box()
    sample = Sample(np.zeros((240, 320, 3), np.uint8), depth, "s")
    view = crop(sample, 300, roi=0.4)
    assert view.meta["transforms"][-1]["centre"] == "foreground"
    cols = np.nonzero(foreground(view.depth))[1]
    assert cols.max() - cols.min() + 1 >= 0.35 * 300  # the 40 px box spans ~40 % of the input


@pytest.mark.parametrize("op", ["crop-resize", "quarter"])
def test_dense_grasps_follow_the_image_like_the_grasps(op):
    s = with_ids(scene_with_marks())
    s = s.replace(dense_grasps=s.grasps, dense_quality=np.arange(4, dtype=np.float32) / 4)
    if op == "crop-resize":
        t = crop(s, size=40, centre="image", crop_size=80)
    else:
        t = warp(s, rotation_zoom_matrix(s.shape, math.pi / 2))
    assert t.dense_grasps == t.grasps
    np.testing.assert_array_equal(t.dense_quality, t.grasp_info["id"] / 4)
