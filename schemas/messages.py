"""The messages of DESIGN §2, one pydantic model each.

Units are SI (m, rad, m/s, s); stamps are integer nanoseconds since the Unix epoch.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, field_validator

from schemas.common import (
    MAX_NAME,
    Angle,
    Count,
    Message,
    Metres,
    Name,
    Speed,
    Stamp,
    SteerAngle,
    Text,
    VehicleId,
    VehicleOrFleet,
)

ControlMode = Literal["global", "local", "settled", "stopped", "reverse", "pivot", "staging"]
GoalId = Annotated[str, Field(min_length=1, max_length=MAX_NAME, pattern=r"^[A-Za-z0-9_.:-]+$")]
PoseSource = Literal["nav200", "sim", "truth", "replay"]
GoalState = Literal["accepted", "active", "succeeded", "aborted", "canceled"]
MAX_COUNTERS = 64


class Pose2D(Message):
    """A planar pose in the site map frame, as measured by localisation (or the simulator's truth)."""

    SCHEMA = "forkfleet.Pose2D"

    stamp: Stamp
    x: Metres
    y: Metres
    theta: Angle
    quality: int = Field(ge=0, le=100, strict=True, description="percent, 100 for truth")
    reflectors: int = Field(ge=0, le=255, strict=True, description="reflectors used by the fix")
    source: PoseSource


class DriveCommand(Message):
    """Drive speed and steering setpoint for the rear drive-and-steer wheel."""

    SCHEMA = "forkfleet.DriveCommand"

    stamp: Stamp
    vehicle: VehicleId
    seq: Count
    v: Speed
    delta: SteerAngle
    mode: ControlMode
    pose_stamp: Stamp = Field(description="stamp of the pose this command answers")


class ControllerState(Message):
    """The controller's navigation variables, Lyapunov values and mode after one pose."""

    SCHEMA = "forkfleet.ControllerState"

    stamp: Stamp
    vehicle: VehicleId
    rho: float = Field(ge=0.0)
    phi: Angle
    alpha: Angle
    theta_e: Angle
    V_g: float = Field(ge=0.0)
    V_l: float = Field(ge=0.0)
    v: Speed
    delta: SteerAngle
    mode: ControlMode
    goal_id: GoalId | None = None
    reason: Text = ""


class Goal(Message):
    """A goal pose for one vehicle (or ``any``), sent to the goal queryable."""

    SCHEMA = "forkfleet.Goal"

    stamp: Stamp
    goal_id: GoalId
    vehicle: Annotated[str, Field(pattern=r"^(any|[a-z0-9][a-z0-9_-]{0,62})$")]
    x: Metres
    y: Metres
    theta: Angle
    tolerance_position: float = Field(default=0.05, gt=0.0, le=10.0, description="m")
    tolerance_heading: float = Field(default=0.02, gt=0.0, le=math.pi, description="rad")
    queue: Literal["replace", "enqueue"] = "replace"
    controller: Literal["hybrid", "global", "robust"] | None = None
    timeout: float | None = Field(default=None, gt=0.0, le=86_400.0, description="s")


class GoalReply(Message):
    """The controller's answer to a goal: accepted, or rejected with the reason."""

    SCHEMA = "forkfleet.GoalReply"

    stamp: Stamp
    goal_id: GoalId
    accepted: bool
    reason: Text = ""


class GoalStatus(Message):
    """One step of a goal's lifecycle: accepted → active → succeeded | aborted | canceled."""

    SCHEMA = "forkfleet.GoalStatus"

    stamp: Stamp
    vehicle: VehicleId
    goal_id: GoalId
    state: GoalState
    reason: Text = ""
    error_position: float | None = Field(default=None, ge=0.0, description="m, distance to the goal")
    error_heading: Angle | None = None
    accepted_at: Stamp | None = None
    started_at: Stamp | None = None
    ended_at: Stamp | None = None
    goal_x: Metres | None = None
    goal_y: Metres | None = None
    goal_theta: Angle | None = None
    tolerance_position: float | None = Field(default=None, gt=0.0)
    tolerance_heading: float | None = Field(default=None, gt=0.0)


class StatusBits(Message):
    """The PLC status word, bit by bit."""

    SCHEMA = "forkfleet.StatusBits"

    ready: bool = False
    enabled: bool = False
    watchdog_tripped: bool = False
    estop: bool = False
    drive_fault: bool = False
    steer_fault: bool = False


class ActuatorFeedback(Message):
    """What the PLC reports: measured speed and steering, status and faults."""

    SCHEMA = "forkfleet.ActuatorFeedback"

    stamp: Stamp
    vehicle: VehicleId
    v: Speed
    delta: SteerAngle
    v_setpoint: Speed = 0.0
    delta_setpoint: SteerAngle = 0.0
    status: StatusBits = Field(default_factory=StatusBits)
    faults: list[Name] = Field(default_factory=list, max_length=16)
    heartbeat_echo: int = Field(default=0, ge=0, le=65535, strict=True)
    odometer: float = Field(default=0.0, description="m")


class EStop(Message):
    """Emergency stop engaged or released for one vehicle."""

    SCHEMA = "forkfleet.EStop"

    stamp: Stamp
    vehicle: VehicleId
    engaged: bool
    source: Name
    reason: Text = ""


class Health(Message):
    """A service's counters, published at 1 Hz."""

    SCHEMA = "forkfleet.Health"

    stamp: Stamp
    service: Name
    vehicle: VehicleOrFleet
    rx: Count = 0
    tx: Count = 0
    rejected: dict[Name, Count] = Field(default_factory=dict, max_length=MAX_COUNTERS)
    overruns: Count = 0
    counters: dict[Name, Count] = Field(default_factory=dict, max_length=MAX_COUNTERS)
    uptime: float = Field(default=0.0, ge=0.0, description="s")

    @field_validator("rejected", "counters")
    @classmethod
    def _sorted(cls, value: dict[str, int]) -> dict[str, int]:
        return dict(sorted(value.items()))
