"""The 7-DoF Franka Panda arm executing top-down grasps under joint position control.

Base placement: :data:`BASE_POSITION` = (-0.5, 0, 0), on the table plane, facing +x. Measured
with :class:`ecnn.sim.ik.PandaKinematics`: every top-down tip pose with x, y in [-0.22, 0.22] m
(what the overhead camera sees at table height) and tip height 0 to 0.25 m (grasp, pre-grasp and
lift heights) is solved at any yaw to 0.2 mm / 0.1°, the closing yaw being taken modulo pi so
that joint 7 stays within ±pi/2 of the angle its heading implies. From (-0.55, 0, 0) the far
corners (0.22, ±0.22) at 0.25 m height are out of reach (6 mm short); from (-0.5, 0, 0) a tip
only 0.25 m from the base at 0.1 m height is (the elbow cannot fold further).

A trial (:meth:`PandaArm.execute`) follows the floating hand's protocol and settings
(:class:`ecnn.sim.hand.HandSettings`):

1. *Approach* (free space, no contact possible): the arm's joints are set directly
   (``resetJointState``, a teleport) to the inverse-kinematics solution of the pre-grasp pose,
   ``approach_m`` above the grasp (and 2 cm above the object's top) with the fingers open; any
   contact there makes the trial INVALID. The motors then hold the pose until it has settled
   and the pre-grasp error is measured from the hand's link state.
2. *Descend*: straight down to the grasp along a joint trajectory through IK waypoints every
   :data:`WAYPOINT_SPACING`, streamed to POSITION_CONTROL motors at :data:`JOINT_FORCE`, then
   held until settled; the grasp error is measured before the fingers close. The stretch in
   free space is not simulated: the arm is set, moving, to the configuration of the trajectory
   where it comes within :data:`~ecnn.sim.outcome.CLEARANCE` of another body (conservative
   advancement), and simulated from there. The descent is guarded: when the hand or a finger
   lands on something (a contact pushing up), the arm stops there instead of shoving, as a real
   arm's guarded move does.
3. *Close* (simulated): both fingers position-controlled to 0 at the finger force and speed,
   until fingers and object are at rest (at most ``close_steps``). Fingers whose closing cannot
   touch the object (not simulated) or that shut on nothing decide the trial: a failure.
4. *Lift* straight up to ``lift_m`` above the grasp height the same way (simulated; a lift that
   leaves the object behind ends as a failure), then *hold* ``hold_steps`` steps.

Success = the object rose more than ``success_lift_m`` and touches both fingers. An unreachable
pose, a colliding or unsettled pre-grasp, a lift that does not reach its height (timeouts), a
physics blow-up or an object leaving the workspace are INVALID. The measured errors of the last
trial are :attr:`PandaArm.last_errors` (a :class:`PoseErrors`, also summarised in
``TrialResult.reason``). The arm is parked after each trial.

The physics settings are the scene's (:class:`ecnn.sim.scene.SimScene`: time step 1/240 s, 150
solver iterations); the arm sets its own fingers' contact dynamics.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pybullet as p

from ecnn.camera import GripperPose
from ecnn.sim.hand import CHECK_EVERY, MAX_HALF_OPENING, MIN_TIP_HEIGHT, WORKSPACE, HandSettings
from ecnn.sim.ik import (
    ARM_JOINTS,
    FINGER_JOINTS,
    HAND_LINK,
    LEFT_FINGER_LINK,
    RIGHT_FINGER_LINK,
    PandaKinematics,
    load_panda,
    pose_error,
    tip_frame,
    top_down_rotation,
)
from ecnn.sim.outcome import (
    CLEARANCE,
    Outcome,
    TrialResult,
    clearance,
    closing_misses,
    left_behind,
    pinched,
    shut_empty,
)
from ecnn.sim.scene import TIME_STEP

BASE_POSITION = (-0.5, 0.0, 0.0)
PARK = np.array([0.0, -1.3, 0.0, -2.9, 0.0, 1.6, math.pi / 4])
"""Folded back over the base: outside the camera's view cone."""
JOINT_FORCE = 87.0
"""Motor force of every arm joint (Nm). The URDF limits the wrist to 12 Nm; with that the wrist
gave way by up to 23° when a finger landed on an object (measured), unlike the stiff hand."""
LANDING_NORMAL_Z = 0.7
LANDING_FORCE = 1.0
"""A contact on the hand or a finger pushing up (normal z above, force in N above) is a landing."""
WAYPOINT_SPACING = 0.01
POSITION_GAIN = 1.0
"""Motor position gain: the arm follows the streamed trajectory closely, like the stiff hand
(0.2 and 0.5 agreed with the hand as often, within the noise of 640 trials)."""
SETTLE_POSITION = 5e-4
"""Joint error (rad) below which a commanded configuration counts as reached."""
SETTLE_VELOCITY = 1e-2
SETTLE_STEPS = 480
"""Step budget for settling at the pre-grasp (free space: a timeout there is INVALID)."""
CONTACT_SETTLE_STEPS = 30
"""Step budget for settling after descending or lifting (contact may hold the arm back)."""
LIFT_TOLERANCE = 0.02
STATIC_LINKS = (-1, 0)
"""Links a vertical move of the tip does not move (the base and the heading joint's link)."""
MIN_CLOSE_STEPS = 16
FINGER_REST = 0.002
OBJECT_REST = 0.01
"""Closing ends once both fingers move slower than FINGER_REST (m/s) and the object slower than
OBJECT_REST (m/s), at the earliest after MIN_CLOSE_STEPS steps."""


@dataclass(frozen=True)
class PoseErrors:
    """Measured tip-frame errors at the pre-grasp and grasp poses (mm, degrees).

    ``landed``: the guarded descent stopped on contact above the grasp pose, so the grasp error
    includes the height it stopped short by.
    """

    pre_grasp_mm: float
    pre_grasp_deg: float
    grasp_mm: float
    grasp_deg: float
    landed: bool = False

    def __str__(self) -> str:
        return (
            f"pre-grasp {self.pre_grasp_mm:.2f} mm {self.pre_grasp_deg:.2f} deg, "
            f"grasp {self.grasp_mm:.2f} mm {self.grasp_deg:.2f} deg"
            + (" (landed on contact)" if self.landed else "")
        )


class TrialAbort(Exception):
    """A trial ends early as INVALID; the message says why."""


class PandaArm:
    """pybullet_data's Franka Panda with a fixed base in ``client``, grasping top-down."""

    def __init__(
        self,
        client: int,
        base_position: tuple[float, float, float] = BASE_POSITION,
        settings: HandSettings | None = None,
    ) -> None:
        self.client = client
        self.settings = settings or HandSettings()
        self.body = load_panda(client, base_position)
        self.kinematics = PandaKinematics(base_position)
        self.last_errors: PoseErrors | None = None
        self._steps = 0
        for link in (LEFT_FINGER_LINK, RIGHT_FINGER_LINK):
            p.changeDynamics(
                self.body,
                link,
                lateralFriction=1.0,
                spinningFriction=0.1,
                frictionAnchor=True,
                physicsClientId=client,
            )
        self.park()

    def close(self) -> None:
        """Release the private kinematics client (the arm stays in the world)."""
        self.kinematics.close()

    def park(self) -> None:
        """Fold the arm out of the camera's view, fingers open, motors holding it there."""
        self._set_joints(PARK)
        self._fingers(MAX_HALF_OPENING, reset=True)
        self._command(PARK)

    def approach(self, pose: GripperPose, object_body: int | None = None) -> PoseErrors:
        """Bring the tip to the pre-grasp, then the grasp pose of ``pose``; measured errors.

        Raises :class:`TrialAbort` when a pose is unreachable, the pre-grasp collides or does
        not settle, or ``object_body`` blows up or leaves the workspace.
        """
        s = self.settings
        target = self._grasp_point(pose)
        yaw = self.kinematics.wrist_yaw(target, pose.yaw)
        rot = top_down_rotation(yaw)
        start = target[2] + s.approach_m
        if object_body is not None:
            start = max(start, p.getAABB(object_body, physicsClientId=self.client)[1][2] + 0.02)
        above = np.array([target[0], target[1], start])
        path = self._line(above, target, yaw, start=None)
        self._set_joints(path[0])
        half = float(np.clip(pose.opening / 2 + s.open_margin_m, 0.005, MAX_HALF_OPENING))
        self._fingers(half, reset=True)
        p.performCollisionDetection(physicsClientId=self.client)
        if p.getContactPoints(bodyA=self.body, physicsClientId=self.client):
            raise TrialAbort("pre-grasp pose is in contact")
        self._command(path[0])
        if not self._settle(path[0], SETTLE_STEPS):
            raise TrialAbort("timeout: the pre-grasp pose did not settle")
        pre = pose_error(*tip_frame(self.client, self.body), above, rot)
        descent = self._trajectory(path, s.descend_speed)
        descent = descent[self._free_descent(descent, s.descend_speed) :]
        moving = (descent[1] - descent[0]) / TIME_STEP if len(descent) > 1 else None
        self._set_joints(descent[0], moving)  # as if it had been streamed there
        self._command(descent[0])
        end, landed = self._follow(descent, object_body, self._landed)
        self._settle(end, CONTACT_SETTLE_STEPS, object_body)
        grasp = pose_error(*tip_frame(self.client, self.body), target, rot)
        return PoseErrors(*pre, *grasp, landed=landed)

    def execute(self, pose: GripperPose, object_body: int) -> TrialResult:
        """Grasp ``object_body`` at ``pose``, lift and hold; the outcome (arm parked after)."""
        s = self.settings
        self.last_errors = None
        self._steps = 0
        z0 = self._object_position(object_body)[2]
        decided = ""
        try:
            self.last_errors = self.approach(pose, object_body)
            if closing_misses(self.client, self.body, FINGER_JOINTS, object_body):
                decided = "closing the fingers cannot touch it"
            else:
                self._close(object_body)
                if shut_empty(self.client, self.body, FINGER_JOINTS, object_body):
                    decided = "the fingers shut on nothing"
                else:
                    decided = self._lift(pose, object_body)
            problem = ""
        except TrialAbort as e:
            problem = str(e)
        rise = float(self._object_position(object_body)[2] - z0)
        if problem:
            result = TrialResult(Outcome.INVALID, rise, self._steps, problem)
        elif (
            not decided
            and rise > s.success_lift_m
            and pinched(self.client, self.body, FINGER_JOINTS, object_body)
        ):
            result = TrialResult(Outcome.SUCCESS, rise, self._steps, f"lifted; {self.last_errors}")
        else:
            early = f" ({decided})" if decided else ""
            result = TrialResult(
                Outcome.FAILURE, rise, self._steps, f"not lifted{early}; {self.last_errors}"
            )
        self.park()
        return result

    def _close(self, object_body: int) -> None:
        """Close the fingers until they and the object have stopped (at most ``close_steps``)."""
        self._fingers(0.0)
        for k in range(1, self.settings.close_steps + 1):
            self._step(object_body)
            if k >= MIN_CLOSE_STEPS and k % CHECK_EVERY == 0 and self._closed(object_body):
                return

    def _lift(self, pose: GripperPose, object_body: int) -> str:
        """Lift ``lift_m`` straight up and hold; why the grasp failed if that was decided early."""
        s = self.settings
        grasp = self._grasp_point(pose)
        lifted = grasp + [0.0, 0.0, s.lift_m]
        here = grasp.copy()
        here[2] = tip_frame(self.client, self.body)[0][2]
        current = np.array([st[0] for st in self._joint_states()])
        yaw = self.kinematics.wrist_yaw(grasp, pose.yaw)
        path = self._line(here, lifted, yaw, start=current)
        lift = self._trajectory(path, s.lift_speed)
        _, dropped = self._follow(lift, object_body, self._dropped(object_body), CHECK_EVERY)
        if dropped:
            return "the object was left behind"
        self._settle(path[-1], CONTACT_SETTLE_STEPS, object_body)
        if abs(tip_frame(self.client, self.body)[0][2] - lifted[2]) > LIFT_TOLERANCE:
            raise TrialAbort("timeout: the arm did not reach its lift height")
        for _ in range(s.hold_steps):
            self._step(object_body)
        self._check(object_body)
        return ""

    # --- outcome decided early ------------------------------------------------------------
    def _closed(self, object_body: int) -> bool:
        """Whether both fingers and the object have come to rest."""
        fingers = p.getJointStates(self.body, FINGER_JOINTS, physicsClientId=self.client)
        speed = np.linalg.norm(p.getBaseVelocity(object_body, physicsClientId=self.client)[0])
        return all(abs(st[1]) < FINGER_REST for st in fingers) and speed < OBJECT_REST

    def _dropped(self, object_body: int) -> Callable[[], bool]:
        """A test that the lifting hand has left the object behind (it cannot succeed any more)."""
        return lambda: left_behind(
            self.client, self.body, object_body, tip_frame(self.client, self.body)[0][2]
        )

    # --- motion --------------------------------------------------------------------------
    @staticmethod
    def _grasp_point(pose: GripperPose) -> np.ndarray:
        """The commanded tip position, kept ``MIN_TIP_HEIGHT`` above the table."""
        target = np.array(pose.position, dtype=np.float64)
        target[2] = max(target[2], MIN_TIP_HEIGHT)
        return target

    def _line(
        self, a: np.ndarray, b: np.ndarray, yaw: float, start: np.ndarray | None
    ) -> list[np.ndarray]:
        """IK solutions along the straight line a -> b, each seeding the next."""
        n = max(1, math.ceil(np.linalg.norm(b - a) / WAYPOINT_SPACING))
        path, q = [], start
        for s in np.linspace(0.0, 1.0, n + 1):
            q = self.kinematics.solve(a + s * (b - a), yaw, start=q)
            if q is None:
                raise TrialAbort(f"unreachable: tip at {np.round(a + s * (b - a), 3).tolist()}")
            path.append(q)
        return path

    @staticmethod
    def _trajectory(path: list[np.ndarray], speed: float) -> list[np.ndarray]:
        """The configurations streamed step by step through the waypoints ``path`` (its first
        included) so that the tip moves at ``speed``."""
        steps = max(1, round(WAYPOINT_SPACING / speed / TIME_STEP))
        out = [path[0]]
        for q0, q1 in itertools.pairwise(path):
            out += [q0 + (q1 - q0) * (k / steps) for k in range(1, steps + 1)]
        return out

    def _follow(
        self,
        trajectory: list[np.ndarray],
        check: int | None,
        stop: Callable[[], bool] | None = None,
        every: int = 1,
    ) -> tuple[np.ndarray, bool]:
        """Command ``trajectory`` (after its first configuration) one configuration per step.

        Returns the configuration the arm was last sent to and whether it stopped early: the
        end of ``trajectory``, or where it was when ``stop()`` (tested every ``every`` steps)
        held.
        """
        for q in trajectory[1:]:
            self._command(q)
            self._step(check)
            if stop is not None and self._steps % every == 0 and stop():
                here = np.array([st[0] for st in self._joint_states()])
                self._command(here)
                return here, True
        return trajectory[-1], False

    def _free_descent(self, trajectory: list[np.ndarray], speed: float) -> int:
        """How many steps of the descent ``trajectory`` touch nothing and need no simulation.

        Conservative advancement: from a configuration whose links (all but the two that a
        vertical descent does not move) are d from every other body, no link moving at most
        twice as fast as the tip (``speed``) can touch anything for (d - :data:`CLEARANCE`) /
        (2 x ``speed`` x TIME_STEP) steps.
        """
        per_step = 2.0 * speed * TIME_STEP
        n = 0
        while n < len(trajectory) - 1:
            self._set_joints(trajectory[n])
            d = clearance(self.client, self.body, STATIC_LINKS)
            advance = math.floor((d - CLEARANCE) / per_step)
            if advance < 1:
                break
            n = min(n + advance, len(trajectory) - 1)
        return n

    def _landed(self) -> bool:
        """Whether something pushes the hand or a finger up (it landed on it)."""
        return any(
            c[3] in (HAND_LINK, LEFT_FINGER_LINK, RIGHT_FINGER_LINK)
            and c[7][2] > LANDING_NORMAL_Z
            and c[9] > LANDING_FORCE
            for c in p.getContactPoints(bodyA=self.body, physicsClientId=self.client)
        )

    def _settle(self, q: np.ndarray, budget: int, check: int | None = None) -> bool:
        """Step until the joints rest at ``q``; False after ``budget`` steps."""
        for _ in range(budget):
            self._step(check)
            states = self._joint_states()
            err = max(abs(st[0] - t) for st, t in zip(states, q, strict=True))
            if err < SETTLE_POSITION and max(abs(st[1]) for st in states) < SETTLE_VELOCITY:
                return True
        return False

    # --- low level -----------------------------------------------------------------------
    def _joint_states(self) -> list:
        return p.getJointStates(self.body, ARM_JOINTS, physicsClientId=self.client)

    def _set_joints(self, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        """Set the arm's joints to ``q`` (moving at ``dq``, default at rest)."""
        dq = np.zeros(len(q)) if dq is None else dq
        for j, angle, speed in zip(ARM_JOINTS, q, dq, strict=True):
            p.resetJointState(self.body, j, float(angle), float(speed), physicsClientId=self.client)

    def _command(self, q: np.ndarray) -> None:
        p.setJointMotorControlArray(
            self.body,
            ARM_JOINTS,
            p.POSITION_CONTROL,
            targetPositions=[float(a) for a in q],
            forces=[JOINT_FORCE] * len(ARM_JOINTS),
            positionGains=[POSITION_GAIN] * len(ARM_JOINTS),
            physicsClientId=self.client,
        )

    def _fingers(self, half_opening: float, reset: bool = False) -> None:
        """Drive both fingers to ``half_opening`` each (optionally setting them there first)."""
        s = self.settings
        for j in FINGER_JOINTS:
            if reset:
                p.resetJointState(self.body, j, half_opening, 0.0, physicsClientId=self.client)
            p.setJointMotorControl2(
                self.body,
                j,
                p.POSITION_CONTROL,
                targetPosition=half_opening,
                force=s.finger_force,
                maxVelocity=s.finger_speed,
                physicsClientId=self.client,
            )

    def _object_position(self, body: int) -> np.ndarray:
        return np.asarray(p.getBasePositionAndOrientation(body, physicsClientId=self.client)[0])

    def _step(self, check: int | None = None) -> None:
        """One simulation step; every few steps, abort if object ``check`` blows up or leaves."""
        p.stepSimulation(physicsClientId=self.client)
        self._steps += 1
        if check is not None and self._steps % CHECK_EVERY == 0:
            self._check(check)

    def _check(self, body: int) -> None:
        """Abort the trial if ``body`` blew up or left the workspace."""
        pos = self._object_position(body)
        speed = np.linalg.norm(p.getBaseVelocity(body, physicsClientId=self.client)[0])
        if not (np.all(np.isfinite(pos)) and speed <= self.settings.max_speed):
            raise TrialAbort("physics blow-up")
        if max(abs(pos[0]), abs(pos[1])) > WORKSPACE or pos[2] < -0.05:
            raise TrialAbort("object left the workspace")
