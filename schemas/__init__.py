"""forkfleet message schemas: pydantic models, the key → model table and the payload codec."""

from schemas.codec import MessageRejected, decode, encode
from schemas.common import FLEET_WIDE, Message, now_ns
from schemas.fleet import DispatchReply, DispatchRequest, FleetStatus, GoalCancel, Mission, MissionStep, VehicleStatus
from schemas.keys import DEFAULT_ROOT, KEY_TABLE, KeyMatch, KeySpec, match_key, model_for_key
from schemas.messages import (
    ActuatorFeedback,
    ControllerState,
    DriveCommand,
    EStop,
    Goal,
    GoalReply,
    GoalStatus,
    Health,
    Pose2D,
    StatusBits,
)

ALL_MODELS: tuple[type[Message], ...] = (
    Pose2D,
    DriveCommand,
    ControllerState,
    Goal,
    GoalReply,
    GoalStatus,
    StatusBits,
    ActuatorFeedback,
    EStop,
    Health,
    GoalCancel,
    Mission,
    MissionStep,
    DispatchRequest,
    DispatchReply,
    VehicleStatus,
    FleetStatus,
)

__all__ = [
    "ALL_MODELS",
    "DEFAULT_ROOT",
    "FLEET_WIDE",
    "KEY_TABLE",
    "ActuatorFeedback",
    "ControllerState",
    "DispatchReply",
    "DispatchRequest",
    "DriveCommand",
    "EStop",
    "FleetStatus",
    "Goal",
    "GoalCancel",
    "GoalReply",
    "GoalStatus",
    "Health",
    "KeyMatch",
    "KeySpec",
    "Message",
    "MessageRejected",
    "Mission",
    "MissionStep",
    "Pose2D",
    "StatusBits",
    "VehicleStatus",
    "decode",
    "encode",
    "match_key",
    "model_for_key",
    "now_ns",
]
