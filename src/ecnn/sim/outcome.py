"""The result of executing one grasp in simulation (floating hand or Panda arm), and the tests
both robots use to skip simulation whose outcome is already known.

- *Free descent*: a robot whose links are ``d`` from every other body cannot touch anything
  before it has moved ``d - CLEARANCE`` (:func:`clearance`), so that stretch of an approach in
  free space is set directly instead of simulated (conservative advancement).
- *Decided failure*: fingers whose closing cannot touch the object (:func:`closing_misses`),
  fingers shut on nothing (:func:`shut_empty`), or a lift that has left the object behind, wholly
  below the fingertips and touching nothing of the robot (:func:`left_behind`), cannot succeed
  any more: the trial ends there as a failure.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import pybullet as p

from ecnn.data.sample import FAILURE, INVALID, SUCCESS

CLEARANCE = 0.002
LOOKAHEAD = 0.05
"""Approaches are simulated from where the robot comes within CLEARANCE (m) of another body
(distances are queried up to LOOKAHEAD)."""
BELOW_TIPS = 0.005
"""An object whose top is this far (m) below the lifting fingertips, touching nothing of the robot,
is left behind."""
SHUT = 0.001
"""Finger joints (m) below this have shut: nothing thicker than twice that lies between them."""


class Outcome(IntEnum):
    """Physics label of a grasp; the values are the dataset label values."""

    SUCCESS = SUCCESS
    FAILURE = FAILURE
    INVALID = INVALID


@dataclass(frozen=True)
class TrialResult:
    """What happened: the outcome, how far the object rose (m), steps simulated, and why."""

    outcome: Outcome
    lift_m: float = 0.0
    steps: int = 0
    reason: str = ""


def clearance(client: int, body: int, static_links: tuple[int, ...] = ()) -> float:
    """Distance (m, at most LOOKAHEAD) from the links of ``body`` not in ``static_links`` to
    every other body in ``client``."""
    ids = (
        p.getBodyUniqueId(i, physicsClientId=client)
        for i in range(p.getNumBodies(physicsClientId=client))
    )
    return min(
        (
            pt[8]
            for other in ids
            if other != body
            for pt in p.getClosestPoints(body, other, LOOKAHEAD, physicsClientId=client)
            if pt[3] not in static_links
        ),
        default=LOOKAHEAD,
    )


def pinched(client: int, body: int, fingers: tuple[int, ...], obj: int) -> bool:
    """Whether ``obj`` touches every finger link of ``body``."""
    return all(p.getContactPoints(body, obj, f, -1, physicsClientId=client) for f in fingers)


def shut_empty(client: int, body: int, fingers: tuple[int, ...], obj: int) -> bool:
    """Whether the ``fingers`` of ``body`` have shut (each below SHUT) without pinching ``obj``."""
    states = p.getJointStates(body, fingers, physicsClientId=client)
    return all(st[0] < SHUT for st in states) and not pinched(client, body, fingers, obj)


def left_behind(client: int, body: int, obj: int, tip_height: float) -> bool:
    """Whether ``obj`` touches ``body`` nowhere and lies wholly BELOW_TIPS below ``tip_height``
    (the lifting fingertips' height): nothing of the robot can reach it any more."""
    top = p.getAABB(obj, physicsClientId=client)[1][2]
    return top < tip_height - BELOW_TIPS and not p.getContactPoints(
        body, obj, physicsClientId=client
    )


def closing_misses(client: int, body: int, fingers: tuple[int, ...], obj: int) -> bool:
    """Whether closing the prismatic ``fingers`` of ``body`` to 0 cannot touch ``obj``.

    True when the robot does not touch ``obj`` now and the fingers' sweep from where they are to
    closed keeps CLEARANCE from it (conservative advancement: a finger ``d`` from the object
    can close by ``d - CLEARANCE``). The fingers are put back as they were.
    """
    if p.getContactPoints(body, obj, physicsClientId=client):
        return False
    states = p.getJointStates(body, fingers, physicsClientId=client)
    travel, misses = 0.0, True
    while misses:
        here = [max(0.0, st[0] - travel) for st in states]
        for joint, q in zip(fingers, here, strict=True):
            p.resetJointState(body, joint, q, 0.0, physicsClientId=client)
        d = min(
            (
                pt[8]
                for f in fingers
                for pt in p.getClosestPoints(body, obj, LOOKAHEAD, f, physicsClientId=client)
            ),
            default=LOOKAHEAD,
        )
        misses = d >= 2 * CLEARANCE
        if not any(here):
            break
        travel += d - CLEARANCE
    for joint, st in zip(fingers, states, strict=True):
        p.resetJointState(body, joint, st[0], st[1], physicsClientId=client)
    return misses
