"""The site file (``forkfleet up --site FILE``): which trucks run where, and the floor they share — the LIF layout,
the keep-out areas LIF does not carry (racks, walls, columns) and where each truck starts. Pydantic, no I/O.

```json
{"vehicles": 4, "layout": "warehouse.lif.json", "keep_out": [{"id": "rack-1", "polygon": [[0, 0], [10, 0], ...]}],
 "start_nodes": {"forklift-1": "P1"}, "traffic": {"clearance": 0.3}}
```

Paths are relative to the site file's folder.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from schemas.common import VEHICLE_ID_PATTERN
from schemas.lif import LifId

Point = tuple[
    Annotated[float, Field(ge=-100_000.0, le=100_000.0, allow_inf_nan=False)],
    Annotated[float, Field(ge=-100_000.0, le=100_000.0, allow_inf_nan=False)],
]
KeepOutId = Annotated[str, Field(pattern=r"^[A-Za-z0-9_.:-]{1,64}$")]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class KeepOut(_Strict):
    """An area no truck may touch (a rack, a wall, a column), as a simple polygon in the map frame, m."""

    id: KeepOutId
    polygon: list[Point] = Field(min_length=3, max_length=10_000)
    kind: Annotated[str, Field(max_length=32)] = "rack"
    """What it is, for people and drawings: ``rack``, ``wall``, ``column``…"""


class TrafficSettings(_Strict):
    """How close trucks may come, and how far ahead grants reach."""

    clearance: float = Field(default=0.3, ge=0.0, le=5.0)
    """m: the least distance between two trucks' footprints (and a footprint and a keep-out) traffic control
    keeps."""
    margin: float = Field(default=0.15, ge=0.0, le=1.0)
    """m: how far a truck may stray from its nominal path (tracking, stopping, docking); every resource's area
    is its swept footprint grown by it."""
    lookahead: float = Field(default=3.0, gt=0.0, le=100.0)
    """m: grants reach at least this far ahead of a truck (beyond its braking distance) when the way is free."""
    wait_timeout: float = Field(default=20.0, gt=0.0, le=3600.0)
    """s a truck may wait on another in a cycle before a deadlock is resolved."""
    rotation_threshold: float = Field(default=math.radians(15.0), gt=0.0, lt=math.pi / 2)
    """rad: a change of heading at a node above this is a stop and turn on the spot; below it the truck drives
    through."""


class SiteFile(_Strict):
    """Everything ``forkfleet up --site`` reads."""

    vehicles: int | list[Annotated[str, Field(pattern=VEHICLE_ID_PATTERN)]] | None = None
    router: str | None = None
    base_port: int = Field(default=4000, ge=1024, le=65000)
    record: str | None = None
    scenario: str | None = None
    root: Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")] = "fleet"
    profile: str | None = None
    profiles: dict[Annotated[str, Field(pattern=VEHICLE_ID_PATTERN)], str] = Field(default_factory=dict)
    controller: dict[str, Any] | None = None
    layout: str | None = None
    """The LIF file of the floor (relative to the site file)."""
    layout_id: LifId | None = None
    """Which of the file's layouts (needed when it has several)."""
    keep_out: list[KeepOut | list[Point]] = Field(default_factory=list, max_length=10_000)
    start_nodes: dict[Annotated[str, Field(pattern=VEHICLE_ID_PATTERN)], LifId] = Field(default_factory=dict)
    parking: list[LifId] = Field(default_factory=list, max_length=10_000)
    """Nodes where a truck with nothing to do may wait without standing in anyone's way (LIF has no such
    notion); without them, the trucks' start nodes."""
    traffic: TrafficSettings = Field(default_factory=TrafficSettings)

    @field_validator("vehicles")
    @classmethod
    def _fleet(cls, value: int | list[str] | None) -> int | list[str] | None:
        if isinstance(value, int) and not 1 <= value <= 100:
            raise ValueError("vehicles must be a count within 1–100 or a list of ids")
        if isinstance(value, list) and (not value or len(set(value)) != len(value)):
            raise ValueError("vehicles must list unique ids")
        return value

    @model_validator(mode="after")
    def _layout_parts(self) -> SiteFile:
        if self.layout is None and (self.keep_out or self.start_nodes or self.layout_id or self.parking):
            raise ValueError('keep_out, start_nodes, parking and layout_id describe a layout: name it with "layout"')
        ids = [area.id for area in self.keep_outs()]
        if len(set(ids)) != len(ids):
            duplicate = next(i for i in ids if ids.count(i) > 1)
            raise ValueError(f"keep-out id {duplicate!r} is used twice")
        return self

    def keep_outs(self) -> list[KeepOut]:
        """The keep-outs, each with an id (``keep-out-<n>`` for a bare polygon)."""
        return [
            area if isinstance(area, KeepOut) else KeepOut(id=f"keep-out-{i + 1}", polygon=area)
            for i, area in enumerate(self.keep_out)
        ]

    def names(self) -> list[str] | None:
        """The trucks' ids, or ``None`` when the file leaves the fleet to the command line."""
        if self.vehicles is None:
            return None
        if isinstance(self.vehicles, int):
            return [f"forklift-{i + 1}" for i in range(self.vehicles)]
        return list(self.vehicles)
