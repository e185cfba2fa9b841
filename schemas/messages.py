"""The messages of ``docs/design.md`` §2, one pydantic model each.

Units are SI (m, rad, m/s, s); stamps are integer nanoseconds since the Unix epoch.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Literal

from pydantic import Field, field_validator

from schemas.common import (
    DEFAULT_MAX_AGE,
    MAX_DISTANCE,
    MAX_NAME,
    Angle,
    Count,
    Distance,
    Identity,
    MaxAge,
    Message,
    Metres,
    Name,
    Reason,
    Speed,
    Stamp,
    SteerAngle,
    ToleranceHeading,
    TolerancePosition,
    VehicleId,
    VehicleOrFleet,
)


class ControllerKind(StrEnum):
    """The controllers a truck can run (``docs/design.md`` §4)."""

    HYBRID = "hybrid"
    """The paper's hybrid law (28): global steering (13) outside Ω_l, local steering (25) inside."""
    GLOBAL = "global"
    """The paper's global law (13) alone."""
    ROBUST = "robust"
    """The hybrid law with what a truck needs to arrive from anywhere: a pose filter, reversing, staging."""


ControlMode = Literal["global", "local", "settled", "staging", "stopped", "route"]
"""What the controller is doing (the wire names of ``services.controller.modes.Mode``)."""
GoalId = Annotated[str, Field(min_length=1, max_length=MAX_NAME, pattern=r"^[A-Za-z0-9_.:-]+$")]
HEX_DIGEST = r"^[0-9a-f]{64}$"
HexDigest = Annotated[str, Field(pattern=HEX_DIGEST)]
"""256 bits as 64 lower-case hex digits."""
PoseSource = Literal["nav200", "sim", "truth", "replay"]
GoalState = Literal["accepted", "active", "succeeded", "aborted", "canceled"]
MAX_COUNTERS = 64
MAX_ESTOP_HOLDS = 16
"""E-stop holds a vehicle keeps at most (the dispatcher, operators, gateways, a dead-man): an engage from one
more source is refused while the truck is already held (it cannot move while any hold is set)."""
SetpointReason = Literal["command", "no_command", "command_timeout", "estop", "disabled", "awaiting_command"]
"""Why the plc wrote the speed it wrote: a fresh command, or which reason made it zero."""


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
    """Drive speed and steering setpoint for the rear drive-and-steer wheel.

    ``epoch`` is drawn at random when a controller starts; ``seq`` counts its commands within that epoch. The
    plc orders commands by ``seq`` within one epoch and takes a new epoch only while it holds the truck at zero.
    """

    SCHEMA = "forkfleet.DriveCommand"
    VERSION = 2

    stamp: Stamp
    vehicle: VehicleId
    epoch: Count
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
    rho: Distance
    phi: Angle
    alpha: Angle
    theta_e: Angle
    V_g: float = Field(ge=0.0, le=1e12)
    V_l: float = Field(ge=0.0, le=1e12)
    v: Speed
    delta: SteerAngle
    mode: ControlMode
    goal_id: GoalId | None = None
    reason: Reason = ""
    epoch: Count = 0
    """The command epoch of the controller that published this (see ``DriveCommand``)."""


class Goal(Message):
    """A goal pose for one vehicle (or ``any``), sent to the goal queryable."""

    SCHEMA = "forkfleet.Goal"

    stamp: Stamp
    goal_id: GoalId
    vehicle: Annotated[str, Field(pattern=r"^(any|[a-z0-9][a-z0-9_-]{0,62})$")]
    x: Metres
    y: Metres
    theta: Angle
    tolerance_position: TolerancePosition = 0.05
    tolerance_heading: ToleranceHeading = 0.02
    queue: Literal["replace", "enqueue"] = "replace"
    controller: ControllerKind | None = Field(default=None, strict=False)
    """The controller for this goal; ``None``: the truck's configured one."""
    timeout: float | None = Field(default=None, gt=0.0, le=86_400.0, description="s")
    max_speed: float | None = Field(default=None, gt=0.0, le=10.0, description="m/s")
    """A speed limit for this goal, below the truck's own (``None``: the truck's)."""
    max_age: MaxAge = DEFAULT_MAX_AGE
    """The sender waits this long for the reply: a receiver that gets the goal later refuses it."""
    node: Annotated[str, Field(min_length=1, max_length=128, pattern=r"^[^\s/]{1,128}$")] | None = None
    """A route goal to this node of the site's layout (at ``x``, ``y``): the truck follows its grants there and
    arrives in the heading the last grant gives; ``None``: a free-space goal, driven straight."""


class GoalReply(Message):
    """The controller's answer to a goal: accepted, or rejected with the reason."""

    SCHEMA = "forkfleet.GoalReply"

    stamp: Stamp
    goal_id: GoalId
    accepted: bool
    reason: Reason = ""


class GoalStatus(Message):
    """One step of a goal's lifecycle: accepted → active → succeeded | aborted | canceled."""

    SCHEMA = "forkfleet.GoalStatus"

    stamp: Stamp
    vehicle: VehicleId
    goal_id: GoalId
    state: GoalState
    reason: Reason = ""
    error_position: float | None = Field(default=None, ge=0.0, le=MAX_DISTANCE, description="m, to the goal")
    error_heading: Angle | None = None
    accepted_at: Stamp | None = None
    started_at: Stamp | None = None
    ended_at: Stamp | None = None
    goal_x: Metres | None = None
    goal_y: Metres | None = None
    goal_theta: Angle | None = None
    tolerance_position: TolerancePosition | None = None
    tolerance_heading: ToleranceHeading | None = None


class StatusBits(Message):
    """The PLC status word, bit by bit."""

    SCHEMA = "forkfleet.StatusBits"

    ready: bool = False
    enabled: bool = False
    watchdog_tripped: bool = False
    estop: bool = False
    drive_fault: bool = False
    steer_fault: bool = False
    field_violated: bool = False
    """Something is inside the safety scanner's protective field: the PLC holds the drive at zero."""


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
    odometer: float = Field(default=0.0, ge=-3e6, le=3e6, description="m")
    setpoint_reason: SetpointReason = "no_command"
    """Why the speed setpoint is what it is (``command``: a fresh command is obeyed)."""
    command_epoch: Count | None = None
    """The epoch of the commands the plc obeys (None: none taken yet)."""
    estop_holds: list[Identity] = Field(default_factory=list, max_length=MAX_ESTOP_HOLDS)
    """Who holds the e-stop engaged (empty: released)."""
    battery: float | None = Field(default=None, ge=0.0, le=100.0, description="%")
    """State of charge, where the PLC reports it (``None``: it does not)."""


class EStop(Message):
    """Engage or release one named e-stop hold of a vehicle.

    ``source`` names the hold: the truck stays stopped while any hold is engaged, and a release clears only
    the sender's own hold — or, from an operator (``operator/<name>``), the hold named in ``hold``.
    """

    SCHEMA = "forkfleet.EStop"

    stamp: Stamp
    vehicle: VehicleId
    engaged: bool
    source: Identity
    reason: Reason = ""
    hold: Identity | None = None
    """On a release by an operator: the hold to release (default: the sender's own)."""
    release_digest: HexDigest | None = None
    """On an engage: the SHA-256 (hex) of the key that alone may release this hold. A release of a hold engaged
    with one must carry the key: on a bus that does not authenticate senders, ``source`` is only a claim."""
    release_key: HexDigest | None = None
    """On a release: the key (64 hex digits) whose SHA-256 the hold's engage carried."""


class FleetHeartbeat(Message):
    """The fleet server's pulse, which every truck must keep hearing (the remote e-stop's dead-man).

    Only its arrival counts: a truck judges it by its own clock when it comes, never by ``stamp`` or ``seq``
    (which are for the recording). With the router's ACL only the dispatcher may put it.
    """

    SCHEMA = "forkfleet.FleetHeartbeat"

    stamp: Stamp
    source: Identity
    seq: Count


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
