"""Pinhole camera, presets and the image-grasp <-> gripper-pose round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ecnn.camera import Camera, GripperPose, Intrinsics, look_at, top_down
from ecnn.errors import ConfigError, DataError
from ecnn.grasp import GraspBatch


def test_sim_preset_matches_design_facts():
    cam = Camera.overhead()
    assert (cam.width, cam.height) == (300, 300)
    assert cam.metres_per_pixel(0.6) * 1000 == pytest.approx(1.46, abs=0.01)
    u, v, d = cam.project(np.array([0.0, 0.0, 0.0]))
    assert (u, v, d) == pytest.approx((150.0, 150.0, 0.6))
    # image right = world +x, image up = world +y
    u, v, _ = cam.project(np.array([0.05, 0.02, 0.0]))
    assert u > 150 and v < 150


def test_realsense_preset():
    cam = Camera.realsense()
    assert (cam.width, cam.height) == (640, 480)
    assert Camera.preset("realsense").intrinsics == cam.intrinsics
    with pytest.raises(ConfigError, match="unknown preset"):
        Camera.preset("kinect9000")


@pytest.mark.parametrize(
    "camera",
    [
        Camera.overhead(),
        Camera.realsense(),
        Camera(Intrinsics(500, 520, 310, 250, 640, 480), top_down(0.8, (0.3, -0.2, 0.05))),
    ],
)
def test_pixel_depth_round_trip(camera):
    rng = np.random.default_rng(1)
    u, v = rng.uniform(0, camera.width, 100), rng.uniform(0, camera.height, 100)
    d = rng.uniform(0.3, 1.2, 100)
    pts = camera.deproject(u, v, d)
    u2, v2, d2 = camera.project(pts)
    assert np.allclose(u2, u, atol=1e-9) and np.allclose(v2, v, atol=1e-9)
    assert np.allclose(d2, d, atol=1e-12)


def test_tilted_camera_projects_points_in_front():
    pose = look_at([0.5, 0.0, 0.5], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    cam = Camera(Intrinsics.from_fov(640, 480, 45), pose)
    u, v, d = cam.project(np.array([0.0, 0.0, 0.0]))
    assert (u, v) == pytest.approx((320, 240)) and d == pytest.approx(np.sqrt(0.5))
    with pytest.raises(ConfigError):
        look_at([0, 0, 1], [0, 0, 0], [0, 0, 1])


@pytest.mark.parametrize(
    "camera",
    [
        Camera.overhead(),
        Camera.realsense(),
        Camera(Intrinsics(500, 520, 310, 250, 640, 480), top_down(0.8, (0.3, -0.2, 0.05))),
    ],
)
def test_grasp_pose_round_trip_exact(camera):
    rng = np.random.default_rng(2)
    n = 200
    g = GraspBatch.create(
        rng.uniform(0, camera.width, n),
        rng.uniform(0, camera.height, n),
        rng.uniform(0.4, 0.9, n),
        rng.uniform(5, 120, n),
        rng.uniform(-np.pi / 2, np.pi / 2, n),
        rng.uniform(0, 1, n),
    )
    poses = camera.to_world(g)
    back = camera.to_image(poses, g.quality)
    assert np.abs(back.data[:, :6] - g.data[:, :6]).max() < 1e-6
    again = camera.to_world(back)
    for p, q in zip(poses, again, strict=True):
        assert np.allclose(p.position, q.position, atol=1e-6)
        assert abs(p.yaw - q.yaw) < 1e-6 and abs(p.opening - q.opening) < 1e-6


def test_to_world_metric_opening_and_yaw():
    cam = Camera.overhead()
    # 100 px at the table (0.6 m) is 100 * 1.456 mm; image angle = world yaw for this camera
    g = GraspBatch.create([150.0], [150.0], 0.6, [100.0], [0.4])
    (pose,) = cam.to_world(g)
    assert isinstance(pose, GripperPose)
    assert pose.opening == pytest.approx(100 * 0.6 / cam.intrinsics.fx)
    assert pose.yaw == pytest.approx(0.4)
    assert pose.position == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    assert cam.to_image([]).data.shape == (0, 7)


def test_resize_crop_and_serialisation(tmp_path):
    cam = Camera.overhead()
    small = cam.resized(150, 150)
    p = np.array([0.03, -0.04, 0.01])
    u, v, _ = cam.project(p)
    us, vs, _ = small.project(p)
    assert (us, vs) == pytest.approx(((u + 0.5) / 2 - 0.5, (v + 0.5) / 2 - 0.5))
    crop = cam.cropped(50, 40, 200, 200)
    uc, vc, _ = crop.project(p)
    assert (uc, vc) == pytest.approx((u - 50, v - 40))
    f = tmp_path / "cam.json"
    f.write_text(json.dumps(cam.to_dict()))
    loaded = Camera.load(f)
    assert loaded.intrinsics == cam.intrinsics and np.allclose(loaded.extrinsics, cam.extrinsics)
    f.write_text('{"fx": 1}')
    with pytest.raises(DataError, match="cam.json"):
        Camera.load(f)
    with pytest.raises(DataError, match="missing.json"):
        Camera.load(tmp_path / "missing.json")
