"""Sensor models: the registry, and each property of the active-stereo (realsense) model."""

from __future__ import annotations

import numpy as np
import pytest

from ecnn.camera import Camera
from ecnn.data.sample import check_images
from ecnn.errors import ConfigError
from ecnn.sim.sensors import SensorModel, StereoSensor, depth_edges, sensor_model

CAMERA = Camera.overhead(size=128)
GREY = np.full((128, 128, 3), 128, np.uint8)


def _sense(model, depth, rgb=GREY, seg=None, seed=0):
    seg = np.zeros(depth.shape, np.int32) if seg is None else seg
    return model.sense(rgb, depth.astype(np.float32), seg, CAMERA, np.random.default_rng(seed))


def _box(near=0.55, far=0.6):
    depth = np.full((128, 128), far, np.float32)
    depth[40:90, 40:90] = near
    seg = np.zeros(depth.shape, np.int32)
    seg[40:90, 40:90] = 1
    return depth, seg


def test_registry_names_the_models_and_refuses_unknown_ones():
    assert isinstance(sensor_model("clean"), SensorModel)
    assert isinstance(sensor_model("realsense"), StereoSensor)
    assert sensor_model("realsense").name == "realsense"
    with pytest.raises(ConfigError, match="--sensor.*kinect.*known"):
        sensor_model("kinect")


def test_noise_grows_with_z_squared():
    model = StereoSensor(quantum_m=1e-6)  # quantisation off: the noise alone
    spread = {}
    for z in (0.4, 0.8):
        _, d = _sense(model, np.full((128, 128), z))
        spread[z] = np.std(d[d > 0] - z)
    np.testing.assert_allclose(spread[0.4], model.noise_a * 0.4**2, rtol=0.05)
    assert 3.5 < spread[0.8] / spread[0.4] < 4.5  # (0.8 / 0.4)^2 = 4


def test_depth_is_quantised_to_a_millimetre():
    _, d = _sense(StereoSensor(), np.random.default_rng(1).uniform(0.4, 0.7, (128, 128)))
    valid = d[d > 0].astype(np.float64)
    np.testing.assert_allclose(valid * 1000, np.round(valid * 1000), atol=1e-3)
    assert len(np.unique(valid)) > 100  # quantised, not constant


def test_holes_are_zero_and_lie_on_edges_not_inside_flat_regions():
    depth, seg = _box()
    _, d = _sense(StereoSensor(), depth, seg=seg)
    check_images(GREY, d)  # 0 = no reading is a valid sensed image
    edges = depth_edges(depth) | (np.abs(np.diff(seg, axis=1, prepend=0)) > 0)
    holes = d == 0
    assert holes[edges].mean() > 0.3
    interior = np.zeros_like(holes)
    interior[50:80, 50:80] = interior[5:30, 5:120] = True
    assert holes[interior].mean() == 0


def test_occlusion_shadow_lies_beside_the_near_edge_with_the_disparity_width():
    depth, _ = _box(near=0.45, far=0.6)
    model = StereoSensor()
    hidden = model.shadow(depth.astype(np.float64), CAMERA)
    fb = CAMERA.intrinsics.fx * model.baseline_m
    width = int(fb * (1 / 0.45 - 1 / 0.6))
    assert width >= 2
    assert hidden[60, 90 : 90 + width].all() and not hidden[60, 90 + width + 1 :].any()
    assert not hidden[60, :90].any()  # only on one side (the second imager's)


def test_holes_on_dark_and_shiny_surfaces():
    depth = np.full((128, 128), 0.6, np.float32)
    rgb, seg = GREY.copy(), np.zeros((128, 128), np.int32)
    rgb[10:50, 10:50], seg[10:50, 10:50] = 5, 1  # a black object, flat on the table
    rgb[70:110, 70:110] = 255  # a saturated highlight
    rgb[10:50:4, 70:110] = 0  # black print on the grey table: not a dark surface
    _, d = _sense(StereoSensor(), depth, rgb=rgb, seg=seg)
    np.testing.assert_allclose((d[12:48, 12:48] == 0).mean(), StereoSensor.dark_dropout, atol=0.05)
    assert (d[70:110, 70:110] == 0).mean() > 0.8
    assert (d[10:50, 70:110] == 0).mean() == 0  # the same depth on the printed table: all read


def test_flying_pixels_lie_between_foreground_and_background():
    depth, seg = _box(near=0.5, far=0.6)
    _, d = _sense(StereoSensor(), depth, seg=seg)
    between = (d > 0.51) & (d < 0.59)
    assert between.sum() > 20
    assert depth_edges(depth)[between].all()  # only on the edges


def test_models_are_seeded():
    depth, seg = _box()
    for model in (SensorModel(), StereoSensor()):
        a, b, c = (_sense(model, depth, seg=seg, seed=s)[1] for s in (0, 0, 1))
        np.testing.assert_array_equal(a, b)
        assert not np.array_equal(a, c)


def test_clean_model_leaves_no_hole():
    depth, seg = _box()
    _, d = _sense(SensorModel(holes=10, edge_dropout=1.0), depth, seg=seg)
    assert (d > 0).all() and np.isfinite(d).all()
