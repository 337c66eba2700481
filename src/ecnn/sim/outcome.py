"""The result of executing one grasp in simulation (floating hand or Panda arm)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from ecnn.data.sample import FAILURE, INVALID, SUCCESS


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
