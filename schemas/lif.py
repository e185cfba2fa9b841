"""VDA's Layout Interchange Format (LIF) 1.x, the layout a vehicle integrator hands to a master control: pydantic
models of the JSON file, read as the standard writes it (camelCase keys).

The structure (LIF 1.0 §8.3): ``metaInformation`` and ``layouts[]``; a layout has ``nodes[]`` (a position and,
per vehicle type, an orientation), ``edges[]`` (a directed connection with, per vehicle type, the vehicle's
orientation on it, the rotations allowed at its ends and a speed limit) and ``stations[]`` (where a vehicle
interacts with its surroundings, through its interaction nodes). A vehicle type may use a node or an edge only if
it has a property entry there.

Fields the standard names but forkfleet does not act on (actions, load restrictions, heights) are read and kept;
fields the standard does not name are kept too (``model_extra``) and ``forkfleet layout check`` warns of them, as
the standard asks of a master control that cannot use a field. Numbers are finite, ids bounded; anything else is
refused with the field at fault. No I/O here: ``services.common.site.layout`` reads files.
"""

from __future__ import annotations

import math
from enum import StrEnum
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

MAX_ID = 128
MAX_ITEMS = 100_000
"""Nodes, edges or stations a layout holds at most (a large site has a few thousand)."""
LifId = Annotated[str, Field(min_length=1, max_length=MAX_ID)]
Text = Annotated[str, Field(max_length=1000)]
Coordinate = Annotated[float, Field(ge=-100_000.0, le=100_000.0, allow_inf_nan=False)]
Orientation = Annotated[float, Field(ge=-math.pi - 1e-4, le=math.pi + 1e-4, allow_inf_nan=False)]
"""rad in [−π, π] (the standard's range; a writer rounding π to 3.1416 is accepted)."""
SUPPORTED_MAJOR = (0, 1)
"""LIF 1.x, and the 0.11 draft it was released from (the same structure). LIF 2.x (``origins``,
``mobileRobotTypes``) is another structure."""


class _Lif(BaseModel):
    model_config = ConfigDict(extra="allow", allow_inf_nan=False, frozen=True, str_max_length=1000)


class RotationAtNode(StrEnum):
    """Which way a vehicle may turn on an edge's start or end node (LIF §8.3.9)."""

    NONE = "NONE"
    CCW = "CCW"
    CW = "CW"
    BOTH = "BOTH"


class OrientationType(StrEnum):
    GLOBAL = "GLOBAL"
    """``vehicleOrientation`` is the vehicle's heading in the map frame."""
    TANGENTIAL = "TANGENTIAL"
    """``vehicleOrientation`` is relative to the edge's direction: 0 forwards, π backwards."""


class ActionParameter(_Lif):
    key: LifId
    value: Text | float | bool | None = None


class Action(_Lif):
    actionType: LifId
    actionDescription: Text | None = None
    requirementType: Text | None = None
    blockingType: Text | None = None
    actionParameters: list[ActionParameter] = Field(default_factory=list, max_length=100)


class LoadRestriction(_Lif):
    unloaded: bool
    loaded: bool
    loadSetNames: list[LifId] = Field(default_factory=list, max_length=100)


class ControlPoint(_Lif):
    x: Coordinate
    y: Coordinate
    weight: float = Field(default=1.0, ge=0.0, allow_inf_nan=False)


class Trajectory(_Lif):
    degree: float = Field(default=1.0, ge=1.0, allow_inf_nan=False)
    knotVector: list[Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]] = Field(max_length=10_000)
    controlPoints: list[ControlPoint] = Field(min_length=2, max_length=10_000)


class Position(_Lif):
    x: Coordinate
    y: Coordinate


class StationPosition(_Lif):
    x: Coordinate
    y: Coordinate
    theta: Orientation | None = None


class VehicleTypeNodeProperty(_Lif):
    vehicleTypeId: LifId
    theta: Orientation | None = None
    """The vehicle's heading on the node (map frame); ``None``: any."""
    actions: list[Action] = Field(default_factory=list, max_length=100)


class VehicleTypeEdgeProperty(_Lif):
    vehicleTypeId: LifId
    vehicleOrientation: Orientation | None = None
    """The vehicle's orientation on the edge (``orientationType`` says relative to what); ``None``: forwards."""
    orientationType: OrientationType = OrientationType.TANGENTIAL
    rotationAllowed: bool = False
    """The vehicle may rotate while on the edge."""
    rotationAtStartNodeAllowed: RotationAtNode = RotationAtNode.BOTH
    rotationAtEndNodeAllowed: RotationAtNode = RotationAtNode.BOTH
    maxSpeed: float | None = Field(default=None, gt=0.0, le=100.0, allow_inf_nan=False)
    """m/s; ``None``: no limit but the vehicle's."""
    maxRotationSpeed: float | None = Field(default=None, gt=0.0, allow_inf_nan=False)
    minHeight: float | None = Field(default=None, ge=0.0, allow_inf_nan=False)
    maxHeight: float | None = Field(default=None, ge=0.0, allow_inf_nan=False)
    loadRestriction: LoadRestriction | None = None
    actions: list[Action] = Field(default_factory=list, max_length=100)
    trajectory: Trajectory | None = None
    reentryAllowed: bool = True


class Node(_Lif):
    nodeId: LifId
    nodeName: Text | None = None
    nodeDescription: Text | None = None
    mapId: LifId
    nodePosition: Position
    vehicleTypeNodeProperties: list[VehicleTypeNodeProperty] = Field(min_length=1, max_length=100)


class Edge(_Lif):
    edgeId: LifId
    edgeName: Text | None = None
    edgeDescription: Text | None = None
    startNodeId: LifId
    endNodeId: LifId
    vehicleTypeEdgeProperties: list[VehicleTypeEdgeProperty] = Field(min_length=1, max_length=100)


class Station(_Lif):
    stationId: LifId
    interactionNodeIds: list[LifId] = Field(max_length=100)
    """Must not be empty (the standard's rule); an empty list is read so that ``layout check`` can name it."""
    stationName: Text | None = None
    stationDescription: Text | None = None
    stationHeight: float | None = Field(default=None, ge=0.0, allow_inf_nan=False)
    stationPosition: StationPosition | None = None


class Layout(_Lif):
    layoutId: LifId
    layoutName: Text | None = None
    layoutVersion: Annotated[str, Field(min_length=1, max_length=64)]
    layoutLevelId: LifId | None = None
    layoutDescription: Text | None = None
    nodes: list[Node] = Field(max_length=MAX_ITEMS)
    edges: list[Edge] = Field(max_length=MAX_ITEMS)
    stations: list[Station] = Field(default_factory=list, max_length=MAX_ITEMS)


class MetaInformation(_Lif):
    projectIdentification: Text
    creator: Text
    exportTimestamp: Annotated[str, Field(min_length=1, max_length=64)]
    lifVersion: Annotated[str, Field(pattern=r"^[0-9]+\.[0-9]+\.[0-9]+$")]

    @field_validator("lifVersion")
    @classmethod
    def _supported(cls, value: str) -> str:
        major = int(value.split(".", 1)[0])
        if major not in SUPPORTED_MAJOR:
            raise ValueError(
                f"LIF {value} is not supported: forkfleet reads LIF 1.x (LIF 2 describes layouts per origin and "
                "mobile robot type, another structure)"
            )
        return value


class LifFile(_Lif):
    """A whole LIF file."""

    metaInformation: MetaInformation
    layouts: list[Layout] = Field(min_length=1, max_length=1000)


def unknown_fields(model: BaseModel, where: str = "") -> list[str]:
    """Every field the standard does not name, anywhere in ``model`` (``layouts[0].nodes[3].colour``)."""
    found = [f"{where}.{name}".lstrip(".") for name in (model.model_extra or {})]
    for name in type(model).model_fields:
        value: Any = getattr(model, name)
        items = value if isinstance(value, list) else [value]
        for i, item in enumerate(items):
            if isinstance(item, BaseModel):
                label = f"{where}.{name}[{i}]" if isinstance(value, list) else f"{where}.{name}"
                found += unknown_fields(item, label.lstrip("."))
    return found
