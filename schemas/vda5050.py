"""VDA 5050 2.0 messages, one pydantic model each, with the standard's field names (``docs/vda5050.md``).

What a master control sends (order, instantActions) is read leniently, as the standard's JSON schema allows:
unknown extra properties are kept, ``allowedDeviationXY`` (the 2.0 text) and ``allowedDeviationXy`` (the 2.0.0
JSON schema) are both accepted, and instant actions may come as ``actions`` (2.0 schema) or ``instantActions``
(the 1.1 name some masters still send). What the gateway publishes (state, visualization, connection, factsheet)
is built here and is checked against the standard's schemas in the tests.
"""

from __future__ import annotations

import datetime as dt
from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import AliasChoices, BaseModel, ConfigDict, Field

from schemas.common import Message, Stamp

PROTOCOL_VERSION = "2.0.0"
"""``version`` exactly as master controls compare it."""
MAJOR_VERSION = "v2"
"""The topic level after the interface name."""
TOPICS = ("order", "instantActions", "state", "visualization", "connection", "factsheet")

MAX_ID = 256
MAX_NODES = 1000
MAX_ACTIONS = 100
Uint32 = Annotated[int, Field(ge=0, le=4_294_967_295)]
Coordinate = Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)]
Id = Annotated[str, Field(min_length=1, max_length=MAX_ID)]


def iso_now(now: dt.datetime | None = None) -> str:
    """An ISO 8601 UTC timestamp with milliseconds and ``Z``, as the standard writes them."""
    moment = (now or dt.datetime.now(dt.UTC)).astimezone(dt.UTC)
    return moment.strftime("%Y-%m-%dT%H:%M:%S.") + f"{moment.microsecond // 1000:03d}Z"


class _Lenient(BaseModel):
    """What a master control sends: extra properties allowed (and kept), values checked."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False, populate_by_name=True, frozen=True)


class _Strict(BaseModel):
    """What the gateway publishes: exactly the standard's fields, ``None`` left out."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, populate_by_name=True)

    def to_json(self) -> bytes:
        return self.model_dump_json(exclude_none=True, by_alias=True).encode()


class Header(_Lenient):
    headerId: Uint32
    timestamp: Annotated[str, Field(max_length=64)]
    version: Annotated[str, Field(max_length=32)]
    manufacturer: Annotated[str, Field(max_length=MAX_ID)]
    serialNumber: Annotated[str, Field(max_length=MAX_ID)]


class BlockingType(StrEnum):
    NONE = "NONE"
    SOFT = "SOFT"
    HARD = "HARD"


class ActionParameter(_Lenient):
    key: Annotated[str, Field(max_length=MAX_ID)]
    value: Any


class Action(_Lenient):
    actionType: Id
    actionId: Id
    actionDescription: Annotated[str, Field(max_length=1024)] | None = None
    blockingType: BlockingType
    actionParameters: Annotated[list[ActionParameter], Field(max_length=MAX_ACTIONS)] = []

    def parameter(self, key: str) -> Any:
        """The value of parameter ``key``, or ``None``."""
        return next((p.value for p in self.actionParameters if p.key == key), None)


class NodePosition(_Lenient):
    x: Coordinate
    y: Coordinate
    theta: Annotated[float, Field(ge=-3.15, le=3.15)] | None = None
    allowedDeviationXY: Annotated[float, Field(ge=0.0, le=1e6)] | None = Field(
        default=None, validation_alias=AliasChoices("allowedDeviationXY", "allowedDeviationXy")
    )
    allowedDeviationTheta: Annotated[float, Field(ge=0.0, le=3.1416)] | None = None
    mapId: Id
    mapDescription: Annotated[str, Field(max_length=1024)] | None = None


class Node(_Lenient):
    nodeId: Id
    sequenceId: Uint32
    nodeDescription: Annotated[str, Field(max_length=1024)] | None = None
    released: bool
    nodePosition: NodePosition | None = None
    actions: Annotated[list[Action], Field(max_length=MAX_ACTIONS)]


class Edge(_Lenient):
    edgeId: Id
    sequenceId: Uint32
    edgeDescription: Annotated[str, Field(max_length=1024)] | None = None
    released: bool
    startNodeId: Id
    endNodeId: Id
    maxSpeed: Annotated[float, Field(ge=0.0, le=1e3)] | None = None
    maxHeight: float | None = None
    minHeight: float | None = None
    orientation: float | None = None
    orientationType: Literal["GLOBAL", "TANGENTIAL"] | None = None
    direction: Annotated[str, Field(max_length=MAX_ID)] | None = None
    rotationAllowed: bool | None = None
    maxRotationSpeed: float | None = None
    trajectory: dict[str, Any] | None = None
    length: float | None = None
    actions: Annotated[list[Action], Field(max_length=MAX_ACTIONS)]


class Order(Header):
    orderId: Id
    orderUpdateId: Uint32
    zoneSetId: Annotated[str, Field(max_length=MAX_ID)] | None = None
    nodes: Annotated[list[Node], Field(min_length=1, max_length=MAX_NODES)]
    edges: Annotated[list[Edge], Field(max_length=MAX_NODES)]


class InstantActions(Header):
    actions: Annotated[list[Action], Field(max_length=MAX_ACTIONS)] = Field(
        validation_alias=AliasChoices("actions", "instantActions")
    )


# -- what the gateway publishes ------------------------------------------------------------------------------
class ActionStatus(StrEnum):
    WAITING = "WAITING"
    INITIALIZING = "INITIALIZING"
    RUNNING = "RUNNING"
    PAUSED = "PAUSED"
    FINISHED = "FINISHED"
    FAILED = "FAILED"


class Reference(_Strict):
    referenceKey: str
    referenceValue: str


class VdaError(_Strict):
    errorType: str
    errorReferences: list[Reference] = []
    errorDescription: str | None = None
    errorLevel: Literal["WARNING", "FATAL"] = "WARNING"


def error(kind: str, description: str, level: Literal["WARNING", "FATAL"] = "WARNING", /, **refs: object) -> VdaError:
    """A VDA 5050 error of type ``kind`` with its references (``orderId="o1"`` → {orderId: "o1"})."""
    references = [Reference(referenceKey=k, referenceValue=str(v)) for k, v in refs.items() if v is not None]
    return VdaError(errorType=kind, errorReferences=references, errorDescription=description[:1024], errorLevel=level)


class Information(_Strict):
    infoType: str
    infoReferences: list[Reference] = []
    infoDescription: str | None = None
    infoLevel: Literal["INFO", "DEBUG"] = "INFO"


class OutNodePosition(_Strict):
    x: float
    y: float
    theta: float | None = None
    allowedDeviationXy: float | None = None
    allowedDeviationTheta: float | None = None
    mapId: str


class NodeState(_Strict):
    nodeId: str
    sequenceId: int
    nodeDescription: str | None = None
    nodePosition: OutNodePosition | None = None
    released: bool


class EdgeState(_Strict):
    edgeId: str
    sequenceId: int
    edgeDescription: str | None = None
    released: bool


class AgvPosition(_Strict):
    x: float
    y: float
    theta: float
    mapId: str
    mapDescription: str | None = None
    positionInitialized: bool
    localizationScore: Annotated[float, Field(ge=0.0, le=1.0)] | None = None
    deviationRange: float | None = None


class Velocity(_Strict):
    vx: float | None = None
    vy: float | None = None
    omega: float | None = None


class BatteryState(_Strict):
    batteryCharge: Annotated[float, Field(ge=0.0, le=100.0)]
    batteryVoltage: float | None = None
    batteryHealth: Annotated[int, Field(ge=0, le=100)] | None = None
    charging: bool
    reach: Annotated[int, Field(ge=0)] | None = None


class ActionState(_Strict):
    actionId: str
    actionType: str | None = None
    actionDescription: str | None = None
    actionStatus: ActionStatus
    resultDescription: str | None = None


class SafetyState(_Strict):
    eStop: Literal["AUTOACK", "MANUAL", "REMOTE", "NONE"]
    fieldViolation: bool


class OutHeader(_Strict):
    headerId: int
    timestamp: str
    version: str = PROTOCOL_VERSION
    manufacturer: str
    serialNumber: str


class State(OutHeader):
    orderId: str
    orderUpdateId: int
    zoneSetId: str | None = None
    lastNodeId: str
    lastNodeSequenceId: int
    nodeStates: list[NodeState]
    edgeStates: list[EdgeState]
    agvPosition: AgvPosition | None = None
    velocity: Velocity | None = None
    driving: bool
    paused: bool | None = None
    newBaseRequest: bool | None = None
    distanceSinceLastNode: float | None = None
    actionStates: list[ActionState]
    batteryState: BatteryState
    operatingMode: Literal["AUTOMATIC", "SEMIAUTOMATIC", "MANUAL", "SERVICE", "TEACHIN"]
    errors: list[VdaError]
    information: list[Information] | None = None
    safetyState: SafetyState


class Visualization(OutHeader):
    agvPosition: AgvPosition | None = None
    velocity: Velocity | None = None


ConnectionState = Literal["ONLINE", "OFFLINE", "CONNECTIONBROKEN"]


class Connection(OutHeader):
    connectionState: ConnectionState


class Factsheet(OutHeader):
    """The vehicle's description; its sections are plain JSON objects built from the vehicle profile."""

    typeSpecification: dict[str, Any]
    physicalParameters: dict[str, Any]
    protocolLimits: dict[str, Any]
    protocolFeatures: dict[str, Any]
    agvGeometry: dict[str, Any]
    loadSpecification: dict[str, Any]


def topic(interface: str, manufacturer: str, serial: str, name: str) -> str:
    """``<interfaceName>/<majorVersion>/<manufacturer>/<serialNumber>/<topic>``."""
    return f"{interface}/{MAJOR_VERSION}/{manufacturer}/{serial}/{name}"


MAX_FRAME = 4_000_000
"""Bytes of one MQTT payload the gateway takes (a larger one is refused before it is parsed)."""


class Vda5050Frame(Message):
    """One MQTT message the gateway received or published, mirrored onto the bus so the recorder keeps it."""

    SCHEMA = "forkfleet.Vda5050Frame"

    stamp: Stamp
    direction: Literal["in", "out"]
    topic: Annotated[str, Field(max_length=1024)]
    payload: Annotated[str, Field(max_length=MAX_FRAME)]
    """The MQTT payload as text (replaced characters where it was not UTF-8)."""
