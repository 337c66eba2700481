"""Joint-space motion of the Panda: free descent, and the arm without its visual meshes."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from ecnn.camera import GripperPose
from ecnn.sim.arm import PandaArm
from ecnn.sim.arm_motion import STATIC_LINKS, WAYPOINT_SPACING
from ecnn.sim.hand import HandSettings
from ecnn.sim.outcome import CLEARANCE, clearance
from ecnn.sim.scene import TIME_STEP, SceneConfig, SimScene

from conftest import rest_cube

CUBE_AT = (0.08, -0.05)
CUBE_YAW = 0.4
SETTINGS = HandSettings()


def cube_world(visual: bool = True) -> tuple[SimScene, PandaArm, int]:
    """A scene without randomisation, an arm (``visual``) and the named cube at rest at
    CUBE_AT turned by CUBE_YAW."""
    scene = SimScene(SceneConfig(randomize=False, sensor=None))
    arm = PandaArm(scene.client, visual=visual)
    return scene, arm, rest_cube(scene.client, CUBE_AT, CUBE_YAW)


@pytest.fixture(scope="module")
def world():
    scene, arm, cube = cube_world()
    yield scene, arm, cube
    scene.close()


def test_the_descent_is_simulated_from_where_the_hand_nears_the_cube(world) -> None:
    scene, arm, _ = world
    speed = SETTINGS.descend_speed
    above, target = np.array([*CUBE_AT, 0.095]), np.array([*CUBE_AT, 0.015])
    path = arm._line(above, target, arm.kinematics.wrist_yaw(target, CUBE_YAW), start=None)
    arm._fingers(0.015, reset=True)  # narrower than the cube: the fingers land on its top
    trajectory = arm._trajectory(path, speed)
    skipped = arm._free_descent(trajectory, speed)
    gaps = []
    for q in trajectory[: skipped + 1]:
        arm._set_joints(q)
        gaps.append(clearance(scene.client, arm.body, STATIC_LINKS))
    assert min(gaps) >= CLEARANCE  # nothing touched in the part that is not simulated
    assert gaps[-1] < CLEARANCE + 2 * 2 * speed * TIME_STEP  # and it goes as far as allowed
    assert skipped * speed * TIME_STEP > 0.03  # most of the way from 9.5 cm to the 5 cm top
    arm.park()


def test_a_line_cut_to_a_length_is_the_start_of_the_whole_line(world) -> None:
    _, arm, _ = world
    a, b = np.array([*CUBE_AT, 0.02]), np.array([*CUBE_AT, 0.17])
    yaw = arm.kinematics.wrist_yaw(a, CUBE_YAW)
    whole = arm._line(a, b, yaw, start=None)
    part = arm._line(a, b, yaw, start=None, length=0.13)
    assert len(part) < len(whole)
    np.testing.assert_array_equal(np.array(part), np.array(whole[: len(part)]))
    end = arm.kinematics.forward(part[-1])[0][2]  # the last waypoint within 13 cm of a
    assert a[2] + 0.13 - WAYPOINT_SPACING < end <= a[2] + 0.13 + 1e-3


def test_without_visual_meshes_the_trials_and_the_images_are_the_same() -> None:
    poses = [
        GripperPose(np.array([*CUBE_AT, 0.015]), CUBE_YAW + np.pi / 2, 0.06),  # success
        GripperPose(np.array([*CUBE_AT, 0.015]), CUBE_YAW, 0.03),  # lands on the top
        GripperPose(np.array([CUBE_AT[0] + 0.09, CUBE_AT[1], 0.015]), CUBE_YAW, 0.06),  # beside
    ]
    runs = []
    for visual in (True, False):
        scene, arm, cube = cube_world(visual)
        try:
            meshes = [s[4] for s in p.getVisualShapeData(arm.body, physicsClientId=scene.client)]
            assert any(b"/visual/" in m for m in meshes) is visual  # else drawn from collision
            image = scene.render()
            state = scene.save()
            results = []
            for pose in poses:
                scene.restore(state)
                results.append(arm.execute(pose, cube))
            runs.append((image, results))
        finally:
            scene.close()
    (image, results), (bare_image, bare_results) = runs
    assert results == bare_results  # outcome, rise, steps and reason: the same physics
    assert [r.outcome.name for r in results] == ["SUCCESS", "FAILURE", "FAILURE"]
    for a, b in zip(image, bare_image, strict=True):
        np.testing.assert_array_equal(a, b)  # the parked arm is never seen


def test_only_shadows_need_the_arms_visual_meshes() -> None:
    assert SceneConfig(appearance="strong").shadows
    assert not SceneConfig().shadows
    assert not SceneConfig(appearance="strong", randomize=False).shadows
