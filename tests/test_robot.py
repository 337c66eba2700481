"""Robot-frame grasps: the pose predict reports is the pose the simulator executes."""

from __future__ import annotations

import json

import numpy as np
import pybullet as p
import pytest
from scipy.spatial.transform import Rotation

from ecnn.camera import Camera
from ecnn.camera_files import camera_info_dict, read_camera, read_extrinsics, write_yaml
from ecnn.data.images import write_depth_png, write_png
from ecnn.experts import create
from ecnn.grasp import GraspBatch
from ecnn.predict import load_observation, predict
from ecnn.robot import robot_grasps
from ecnn.sim.hand import TIP_OFFSET, FloatingHand
from ecnn.sim.objects import parse_objects
from ecnn.sim.scene import SceneConfig, SimScene


def _executed(hand: FloatingHand, grasp: GraspBatch, camera: Camera) -> tuple[np.ndarray, ...]:
    """Fingertip centre, hand rotation and opening the simulator executes for ``grasp``."""
    pose = camera.to_world(grasp)[0]  # what ecnn trial hands to the robot
    hand._set([*pose.position, pose.yaw], pose.opening / 2)
    link = next(
        j
        for j in range(p.getNumJoints(hand.body, physicsClientId=hand.client))
        if p.getJointInfo(hand.body, j, physicsClientId=hand.client)[12] == b"hand"
    )
    origin, quat = p.getLinkState(
        hand.body, link, computeForwardKinematics=True, physicsClientId=hand.client
    )[4:6]
    rot = np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
    return np.asarray(origin) + TIP_OFFSET * rot[:, 2], rot, pose.opening


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two gripper rotations, a parallel-jaw grasp being symmetric under a half
    turn about its approach (z) axis."""
    flip = np.diag([-1.0, -1.0, 1.0])
    return min(
        np.degrees(np.linalg.norm(Rotation.from_matrix(a.T @ b @ f).as_rotvec()))
        for f in (np.eye(3), flip)
    )


@pytest.mark.parametrize("index", [3, 61])
def test_predicted_pose_matches_the_simulated_hand(tmp_path, index):
    spec = parse_objects("test")[index]  # random_urdfs 750-899, never the 900-999 hold-out
    rng = np.random.default_rng(index)
    with SimScene(SceneConfig(randomize=False)) as sim:
        hand = FloatingHand(sim.client)
        obs = sim.observe(sim.drop(spec, rng), rng)
        write_png(tmp_path / "rgb.png", obs.rgb)
        write_depth_png(tmp_path / "depth.png", obs.depth)  # 16-bit millimetres
        write_yaml(tmp_path / "camera_info.yaml", camera_info_dict(sim.camera))
        write_yaml(tmp_path / "handeye.yaml", {"matrix": sim.camera.extrinsics.tolist()})
        camera = read_camera(tmp_path / "camera_info.yaml")
        extrinsics = read_extrinsics(tmp_path / "handeye.yaml")
        loaded = load_observation(tmp_path / "rgb.png", tmp_path / "depth.png", camera, extrinsics)
        doc = predict(loaded, create("gqcnn"), candidates=40, proposals=0).to_dict(top=8)
        assert doc["frame"] == "base" and len(doc["grasps"]) == 8
        for g in doc["grasps"]:
            grasp = GraspBatch.create(g["u"], g["v"], g["depth"], g["width"], g["angle"])
            tip, rot, opening = _executed(hand, grasp, sim.camera)
            r = g["robot"]
            mine = Rotation.from_quat(r["quaternion"]).as_matrix()
            assert np.linalg.norm(np.asarray(r["position"]) - tip) < 0.002
            assert _angle_deg(mine, rot) < 1.0
            assert abs(r["width"] - opening) < 0.002
            np.testing.assert_allclose(r["approach"], [0, 0, -1], atol=1e-9)  # top-down
            np.testing.assert_allclose(r["approach"], mine[:, 2], atol=1e-9)
            assert r["quality"] == g["quality"]


def test_frame_axes_follow_the_camera():
    """A tilted camera: approach is its optical axis, closing lies in the image plane."""
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("x", 150, degrees=True).as_matrix()
    t[:3, 3] = [0.3, 0.0, 0.5]
    cam = Camera(Camera.realsense().intrinsics, t)
    g = GraspBatch.create([320, 100], [240, 50], [0.5, 0.6], [60, 30], [0.0, 1.0], [0.9, 0.2])
    for pose, angle in zip(robot_grasps(cam, g), (0.0, 1.0), strict=True):
        r = pose.rotation
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        np.testing.assert_allclose(pose.approach, t[:3, 2], atol=1e-12)
        in_camera = t[:3, :3].T @ pose.closing  # x right, y down: image angle is -atan2(y, x)
        assert in_camera[2] == pytest.approx(0.0, abs=1e-12)
        assert -np.arctan2(in_camera[1], in_camera[0]) == pytest.approx(angle)
    assert robot_grasps(cam, g)[0].width == pytest.approx(60 * 0.5 / 615.0)


def test_the_readme_example_grasps_the_object_in_the_base_frame(capsys):
    """``examples/robot`` through ``ecnn predict`` as the README runs it: the best grasp lies on
    the object, whose base-frame position the generating script recorded."""
    from ecnn.cli import main
    from ecnn.fileio import read_json

    from conftest import ROOT

    ex = ROOT / "examples" / "robot"
    args = ["--rgb", ex / "rgb.png", "--depth", ex / "depth.png"]
    args += ["--camera", ex / "camera_info.yaml", "--extrinsics", ex / "handeye.yaml"]
    assert main(["predict", *map(str, args), "--top", "3", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    obj = np.asarray(read_json(ex / "scene.json")["object_position_base_m"])
    best = doc["grasps"][0]["robot"]
    assert doc["frame"] == "base"
    assert np.linalg.norm(np.asarray(best["position"])[:2] - obj[:2]) < 0.03
    assert 0 < best["position"][2] < 0.1 and 0.005 < best["width"] < 0.08
