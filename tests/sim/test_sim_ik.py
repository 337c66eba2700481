"""Panda kinematics: top-down rotations, pose errors, wrist yaw choice and iterated IK."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ecnn.sim.ik import (
    LOWER,
    UPPER,
    PandaKinematics,
    pose_error,
    shared_kinematics,
    top_down_quaternion,
    top_down_rotation,
)


@pytest.fixture(scope="module")
def kinematics():
    k = PandaKinematics((-0.5, 0.0, 0.0))
    yield k
    k.close()


def test_top_down_rotation_points_down_with_closing_axis_at_yaw() -> None:
    rot = top_down_rotation(0.3)
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    np.testing.assert_allclose(rot[:, 2], [0, 0, -1])
    np.testing.assert_allclose(rot[:, 1], [math.cos(0.3), math.sin(0.3), 0])


def test_pose_error_counts_a_half_turn_as_the_same_grasp() -> None:
    target = np.zeros(3)
    same = pose_error(
        np.array([0.003, 0, 0]), top_down_rotation(0.2 + np.pi), target, top_down_rotation(0.2)
    )
    assert same == pytest.approx((3.0, 0.0), abs=1e-6)
    off = pose_error(target, top_down_rotation(0.25), target, top_down_rotation(0.2))
    assert off[1] == pytest.approx(math.degrees(0.05), rel=1e-6)


def test_pose_error_is_the_rotation_angle_to_the_nearer_of_the_two_grasps() -> None:
    rng = np.random.default_rng(0)
    flip = np.diag([-1.0, -1.0, 1.0])
    for scale in (1e-4, 1e-2, 1.0, 3.0):
        for _ in range(50):
            target = top_down_rotation(rng.uniform(-4, 4))
            rot = Rotation.from_rotvec(rng.normal(size=3) * scale).as_matrix() @ target
            angle = min(
                Rotation.from_matrix(target @ f @ rot.T).magnitude() for f in (np.eye(3), flip)
            )
            assert pose_error(np.zeros(3), rot, np.zeros(3), target)[1] == pytest.approx(
                math.degrees(angle), abs=1e-7
            )


def test_top_down_quaternion_is_the_top_down_rotation() -> None:
    for yaw in np.linspace(-4, 4, 17):
        matrix = Rotation.from_quat(top_down_quaternion(yaw)).as_matrix()
        np.testing.assert_allclose(matrix, top_down_rotation(yaw), atol=1e-9)


def test_wrist_yaw_is_the_same_axis_and_centres_joint_7(kinematics) -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        position = np.array([*rng.uniform(-0.22, 0.22, 2), 0.05])
        yaw = rng.uniform(-np.pi, np.pi)
        chosen = kinematics.wrist_yaw(position, yaw)
        assert math.sin(chosen - yaw) == pytest.approx(0.0, abs=1e-9)
        q7 = kinematics.seed(position, chosen)[6]
        assert -np.pi / 2 - 1e-9 <= q7 < np.pi / 2 + 1e-9


def test_solutions_reach_the_camera_workspace_at_any_yaw(kinematics) -> None:
    rng = np.random.default_rng(1)
    for _ in range(60):
        position = np.array([*rng.uniform(-0.22, 0.22, 2), rng.uniform(0.0, 0.25)])
        yaw = kinematics.wrist_yaw(position, rng.uniform(-np.pi / 2, np.pi / 2))
        q = kinematics.solve(position, yaw)
        assert q is not None, (position, yaw)
        assert np.all(q >= LOWER) and np.all(q <= UPPER)
        mm, deg = pose_error(*kinematics.forward(q), position, top_down_rotation(yaw))
        assert mm < 0.2 and deg < 0.1


def test_out_of_reach_gives_none(kinematics) -> None:
    assert kinematics.solve(np.array([1.0, 0.0, 0.05]), 0.0) is None


def test_the_shared_twin_solves_as_a_fresh_one(kinematics) -> None:
    shared = shared_kinematics((-0.5, 0.0, 0.0))
    assert shared is shared_kinematics((-0.5, 0.0, 0.0))
    target, yaw = np.array([0.1, -0.1, 0.05]), 0.7
    shared.solve(np.array([-0.1, 0.15, 0.2]), -1.0)  # leaves the twin elsewhere
    np.testing.assert_array_equal(shared.solve(target, yaw), kinematics.solve(target, yaw))
