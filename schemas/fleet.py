"""Messages between the operator CLI, the dispatcher and the controllers (beyond the per-vehicle topics)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from schemas.common import (
    DEFAULT_MAX_AGE,
    MAX_DISTANCE,
    Angle,
    Identity,
    MaxAge,
    Message,
    Metres,
    Name,
    Reason,
    Stamp,
    ToleranceHeading,
    TolerancePosition,
    VehicleId,
)
from schemas.messages import GoalId, GoalState

Target = Annotated[str, Field(pattern=r"^(any|[a-z0-9][a-z0-9_-]{0,62})$")]


class GoalCancel(Message):
    """Cancel a vehicle's goal (its current one when ``goal_id`` is None), sent to ``<v>/goal/cancel``."""

    SCHEMA = "forkfleet.GoalCancel"

    stamp: Stamp
    goal_id: GoalId | None = None
    reason: Reason = "canceled by operator"
    max_age: MaxAge = DEFAULT_MAX_AGE


class MissionStep(Message):
    """A pose, or (with a site layout) a node or a station of it (then ``x``, ``y``, ``theta`` are not used), and the
    time to wait there."""

    SCHEMA = "forkfleet.MissionStep"

    x: Metres = 0.0
    y: Metres = 0.0
    theta: Angle = 0.0
    tolerance_position: TolerancePosition = 0.05
    tolerance_heading: ToleranceHeading = 0.02
    dwell: float = Field(default=0.0, ge=0.0, le=3600.0, description="s to wait at the pose")
    node: Annotated[str, Field(min_length=1, max_length=128, pattern=r"^[^\s/]{1,128}$")] | None = None
    station: Annotated[str, Field(min_length=1, max_length=128, pattern=r"^[^\s/]{1,128}$")] | None = None

    @model_validator(mode="after")
    def _one_place(self) -> MissionStep:
        if self.node is not None and self.station is not None:
            raise ValueError("a mission step is a node or a station, not both")
        return self


class Mission(Message):
    """An ordered list of poses with dwell times, for one vehicle or ``any``."""

    SCHEMA = "forkfleet.Mission"

    stamp: Stamp
    mission_id: GoalId
    vehicle: Target = "any"
    steps: list[MissionStep] = Field(min_length=1, max_length=100)
    reassign: bool = True
    """Hand the rest of the mission to another truck if this one goes offline."""
    max_age: MaxAge = DEFAULT_MAX_AGE


class DispatchRequest(Message):
    """A CLI request to the dispatcher: cancel or e-stop (goals and missions travel as themselves)."""

    SCHEMA = "forkfleet.DispatchRequest"

    stamp: Stamp
    action: Literal["cancel", "estop", "release"]
    vehicle: Target
    """A vehicle id, or ``any`` for every vehicle (e-stop and release only)."""
    source: Identity = "cli"
    reason: Reason = ""
    max_age: MaxAge = DEFAULT_MAX_AGE


class DispatchReply(Message):
    SCHEMA = "forkfleet.DispatchReply"

    stamp: Stamp
    accepted: bool
    reason: Reason = ""
    vehicle: VehicleId | None = None
    goal_id: GoalId | None = None
    vehicles: list[VehicleId] = Field(default_factory=list, max_length=1000)


class VehicleStatus(Message):
    SCHEMA = "forkfleet.VehicleStatus"

    vehicle: VehicleId
    services: list[Name] = Field(default_factory=list, max_length=16)
    pose: list[float] | None = Field(default=None, min_length=3, max_length=3)
    pose_age: float | None = Field(default=None, ge=0.0)
    """s since the last pose arrived at the dispatcher (its clock) ..."""
    pose_stamp: Stamp | None = None
    """... and the pose's own stamp: behind a slow link a pose arrives late, and only its stamp says how late."""
    mode: Reason = ""
    goal_id: GoalId | None = None
    goal_state: GoalState | None = None
    error_position: float | None = Field(default=None, ge=0.0, le=MAX_DISTANCE)
    error_heading: float | None = None
    last_fault: Reason = ""
    estop_holds: list[Identity] = Field(default_factory=list, max_length=16)
    queued: int = Field(default=0, ge=0)
    mission_id: GoalId | None = None
    idle: bool = True
    online: bool = True
    """Every onboard service's liveliness token is seen (across the truck's link)."""
    since: Stamp | None = None
    """When the truck last came online or went offline, by the dispatcher's clock."""
    offline_reason: Reason = ""
    traffic: Reason = ""
    """What traffic control says of it, with a site layout: ``idle``, ``granted to A3 of B2D``, ``waiting for
    forklift-2 at N7``, ``e-stopped``."""


class FleetStatus(Message):
    SCHEMA = "forkfleet.FleetStatus"

    stamp: Stamp
    vehicles: list[VehicleStatus] = Field(default_factory=list, max_length=1000)


class ControllerParams(Message):
    """A controller's settings, published when it starts and every 10 s (recorded with every log)."""

    SCHEMA = "forkfleet.ControllerParams"

    stamp: Stamp
    vehicle: VehicleId
    controller: Name
    settings: dict[Name, float | str | bool] = Field(default_factory=dict, max_length=256)
