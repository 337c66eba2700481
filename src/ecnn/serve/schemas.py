"""The service's documented responses (the OpenAPI page); ``/grasps`` returns the
``predict --json`` document itself, these models only describe it."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class RobotPose(BaseModel):
    """A gripper pose in the response's ``frame`` (see the README's frames)."""

    position: list[float] = Field(description="fingertip centre, metres (x, y, z)")
    quaternion: list[float] = Field(description="gripper rotation as (x, y, z, w)")
    width: float = Field(description="opening width, metres")
    approach: list[float] = Field(description="unit approach vector (the gripper's z axis)")
    closing: list[float] = Field(description="unit closing axis (the gripper's y axis)")
    quality: float


class Grasp(BaseModel):
    """One grasp: image pixels and angle (radians), width in pixels, and its pose."""

    model_config = ConfigDict(extra="allow")

    u: float
    v: float
    angle: float
    width: float
    quality: float
    depth: float = Field(description="gripper tip depth along the optical axis, metres")
    width_m: float | None = None
    robot: RobotPose | None = None


class GraspsDocument(BaseModel):
    """The ``predict --json`` document."""

    model_config = ConfigDict(extra="allow")

    rgb: str
    depth: str
    candidates: int
    grasps: list[Grasp]
    frame: str | None = Field(None, description="base, camera or world (when a camera is known)")


class ExpertInfo(BaseModel):
    """One expert of the loaded scorer."""

    name: str
    inputs: str
    weights: str | None
    fingerprint: str


class Experts(BaseModel):
    """The loaded scorer: its combiner and experts."""

    combiner: str
    experts: list[ExpertInfo]


class Health(BaseModel):
    """Liveness and what the service has done so far."""

    status: str
    combiner: str
    requests: int
    errors: int
    uptime_s: float


class Error(BaseModel):
    """A refused request; ``error`` is the message ``ecnn predict`` prints for the same input."""

    error: str
