"""forkfleet's reference warehouse: a small real site, 50 m × 30 m, written as a LIF 1.0 layout and a site file.

```
 y=30 +----------------------------------------------------------------+ wall
      |  top aisle, one way east  >  >  >  >  >  >  >  >  >  >  >  >   |  |
      |  R0 |^|  R1 |v|  R2 |^|  R3 |v|  R4 |^|  R5 |v|             corridor:
      |  :: |^|  :: |v|  :: |^|  :: |v|  :: |^|  :: |v|             one lane
      |  :: |^|  :: |v|  :: |^|  :: |v|  :: |^|  :: |v|            both ways,
      |  :: |^|  :: |v|  :: |^|  :: |v|  :: |^|  :: |v|            a passing
      |  :: |^|  :: |v|  :: |^|  :: |v|  :: |^|  :: |v|              place
      |  main aisle, two lanes: west <  <  <  <  <  <  <  <  <  <  <  <    |
      |                         east >  >  >  >  >  >  >  >  >  >  >  >    |
      |  parking P1 … P12 on spurs off the eastbound lane                  |
 y=0  +----------------------------------------------------------------+
```

Six one-way aisles, alternately north and south, each with five stations on the rack face west of it (``::``),
joined by the top aisle and the main aisle; the corridor on the east side is one lane both ways with a passing
place in the middle. Stations are docked forks first, from a spur off the aisle's lane, and left in reverse: the
truck turns on the spot on the lane node, drives in, backs out and turns back.

The geometry follows the paper's truck (3.15 m with its forks, 1.1 m wide, turning on the spot within about
1.8 m): a truck docked at a station leaves the lane in front of it free, a truck turns on a lane without
touching a rack, and the main aisle's two lanes are far enough apart that a truck on one never holds the other.
Pure: ``lif()`` and ``site()`` return the JSON objects.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

from schemas.vehicle import PAPER_TRUCK

VEHICLE_TYPE = PAPER_TRUCK.name
WIDTH, HEIGHT, WALL = 50.0, 30.0, 0.3
LANE_FROM_FACE = 3.3
"""m from a station's rack face to the lane in front of it: a docked truck (2.05 m from the face) leaves the
lane's swept band clear by more than the clearance."""
AISLE = 5.3
"""m between the rack faces of an aisle: the lane, and room for a truck turning on it."""
DOCK_FROM_FACE = 0.4
"""m from the rack face to a docked truck's reference point (the fork carriage 5 cm from the face)."""
STATION_PITCH = 2.8
STATIONS_PER_AISLE = 5
BAY_WIDTH, BAY_DEPTH = 1.3, 1.2
"""The notch in a rack where a docked truck's forks go (wider than the body where the forks meet it)."""
LANE_SPEED, SPUR_SPEED, NARROW_SPEED = 1.0, 0.5, 0.8
MAIN_EAST, MAIN_WEST = 4.9, 6.7
"""The main aisle's lanes (y): parking spurs off the eastbound one."""
RACK_Y = (8.9, 24.9)
"""The racks' south and north ends: a truck turns into an aisle from the westbound lane, and onto the top lane,
clear of them."""
TOP = 27.0
AISLES = 6
RACK_DEEP = 2.4
FIRST_RACK = 1.5
"""The rack against the west wall: single deep, with room behind its bays."""
CORRIDOR, SIDING = 47.6, 45.7
"""The corridor's lane and its passing place (x)."""
SIDING_Y = (8.5, 15.8, 17.8, 25.1)
"""The passing place leaves the corridor at the first y, runs along x = SIDING between the middle two, and joins
it again at the last (slopes under 15°, driven through; no turning on it)."""
PARKING_WALL_GAP = 0.2
"""m between a parked truck's fork tips and the south wall."""


def aisle_faces() -> list[float]:
    """The x of each aisle's station face (the east face of the rack west of it)."""
    faces, x = [], WALL + FIRST_RACK  # the first rack stands against the west wall
    for _ in range(AISLES):
        faces.append(round(x, 3))
        x += AISLE + RACK_DEEP
    return faces


def lanes() -> list[float]:
    return [round(face + LANE_FROM_FACE, 3) for face in aisle_faces()]


def station_ys() -> list[float]:
    middle = (RACK_Y[0] + RACK_Y[1]) / 2
    return [round(middle + (i - (STATIONS_PER_AISLE - 1) / 2) * STATION_PITCH, 3) for i in range(STATIONS_PER_AISLE)]


def parking_xs() -> list[float]:
    """Parking places between the aisles' junctions on the main aisle (a turn into a spur clear of them)."""
    out: list[float] = []
    junctions = lanes()
    for left, right in itertools.pairwise([WALL + FIRST_RACK, *junctions, CORRIDOR]):
        span = right - left
        count = int((span - 4.0) // STATION_PITCH) + 1 if span >= 4.0 else 0
        start = (left + right) / 2 - (count - 1) * STATION_PITCH / 2
        out += [round(start + i * STATION_PITCH, 3) for i in range(count)]
    return out


@dataclass
class LayoutBuilder:
    """Nodes, edges and stations of one vehicle type, written out as LIF."""

    nodes: dict[str, dict[str, Any]] = field(default_factory=dict)
    edges: list[dict[str, Any]] = field(default_factory=list)
    stations: list[dict[str, Any]] = field(default_factory=list)

    def node(self, nid: str, x: float, y: float, theta: float | None = None, name: str | None = None) -> str:
        if nid not in self.nodes:
            prop: dict[str, Any] = {"vehicleTypeId": VEHICLE_TYPE}
            if theta is not None:
                prop["theta"] = round(theta, 6)
            self.nodes[nid] = {
                "nodeId": nid,
                **({"nodeName": name} if name else {}),
                "mapId": "ground",
                "nodePosition": {"x": round(x, 3), "y": round(y, 3)},
                "vehicleTypeNodeProperties": [prop],
            }
        return nid

    def edge(
        self, a: str, b: str, speed: float, reverse: bool = False, turns: tuple[bool, bool] = (True, True)
    ) -> None:
        self.edges.append(
            {
                "edgeId": f"{a}-{b}",
                "startNodeId": a,
                "endNodeId": b,
                "vehicleTypeEdgeProperties": [
                    {
                        "vehicleTypeId": VEHICLE_TYPE,
                        "vehicleOrientation": round(math.pi, 6) if reverse else 0.0,
                        "orientationType": "TANGENTIAL",
                        "rotationAllowed": False,
                        "rotationAtStartNodeAllowed": "BOTH" if turns[0] else "NONE",
                        "rotationAtEndNodeAllowed": "BOTH" if turns[1] else "NONE",
                        "maxSpeed": speed,
                    }
                ],
            }
        )

    def lane(self, ids: list[str], speed: float, both_ways: bool = False, turns: bool = True) -> None:
        for a, b in itertools.pairwise(ids):
            self.edge(a, b, speed, turns=(turns, turns))
            if both_ways:
                self.edge(b, a, speed, turns=(turns, turns))

    def spur(self, lane_node: str, dock: str, station: str | None, name: str) -> None:
        """In forks first, out in reverse; no turning on the dock itself."""
        self.edge(lane_node, dock, SPUR_SPEED, turns=(True, False))
        self.edge(dock, lane_node, SPUR_SPEED, reverse=True, turns=(False, True))
        if station is not None:
            position = self.nodes[dock]["nodePosition"]
            theta = self.nodes[dock]["vehicleTypeNodeProperties"][0]["theta"]
            self.stations.append(
                {
                    "stationId": station,
                    "interactionNodeIds": [dock],
                    "stationName": name,
                    "stationPosition": {
                        "x": round(position["x"] + math.cos(theta), 3),
                        "y": round(position["y"] + math.sin(theta), 3),
                        "theta": theta,
                    },
                }
            )


def _build() -> LayoutBuilder:
    b = LayoutBuilder()
    xs, ys = lanes(), station_ys()
    letters = "ABCDEF"
    # The main aisle: eastbound (parking spurs off it) and westbound, with a node where each aisle meets it.
    park = parking_xs()
    east_nodes = sorted(
        [(x, b.node(f"{letters[i]}e", x, MAIN_EAST)) for i, x in enumerate(xs)]
        + [(x, b.node(f"M{i + 1:02d}", x, MAIN_EAST)) for i, x in enumerate(park)]
        + [(CORRIDOR, b.node("Ke", CORRIDOR, MAIN_EAST))]
    )
    b.lane([n for _, n in east_nodes], LANE_SPEED)
    park_y = WALL + PARKING_WALL_GAP + PAPER_TRUCK.geometry.front_overhang + PAPER_TRUCK.geometry.fork_length
    for i, x in enumerate(park):
        dock = b.node(f"P{i + 1}", x, park_y, -math.pi / 2, name=f"parking {i + 1}")
        b.spur(f"M{i + 1:02d}", dock, None, "")
    west_nodes = sorted(
        [(x, b.node(f"{letters[i]}w", x, MAIN_WEST)) for i, x in enumerate(xs)]
        + [(CORRIDOR, b.node("Kw", CORRIDOR, MAIN_WEST))],
        reverse=True,
    )
    b.lane([n for _, n in west_nodes], LANE_SPEED)
    # The top aisle, one way east.
    top = [b.node(f"{letters[i]}t", x, TOP) for i, x in enumerate(xs)] + [b.node("Kt", CORRIDOR, TOP)]
    b.lane(top, LANE_SPEED)
    # The aisles, alternately north (from the main aisle's westbound lane, up to the top) and south.
    for i, x in enumerate(xs):
        letter = letters[i]
        nodes = [b.node(f"{letter}{k + 1}", x, y) for k, y in enumerate(ys)]
        face = aisle_faces()[i]
        for k, node in enumerate(nodes):
            dock = b.node(f"{node}D", face + DOCK_FROM_FACE, ys[k], math.pi)
            b.spur(node, dock, f"S-{node}", f"aisle {letter}, bay {k + 1}")
        if i == 0:  # north, where the westbound lane ends: it turns up the aisle, or back east
            b.lane([f"{letter}w", *nodes, f"{letter}t"], LANE_SPEED)
            b.lane([f"{letter}w", f"{letter}e"], LANE_SPEED)
        elif i % 2 == 0:  # north: from either main-aisle lane up to the top
            b.lane([f"{letter}e", f"{letter}w", *nodes, f"{letter}t"], LANE_SPEED)
        else:  # south: from the top down to either main-aisle lane
            b.lane([f"{letter}t", *reversed(nodes), f"{letter}w", f"{letter}e"], LANE_SPEED)
    # The corridor: one lane both ways from the main aisle to the top, a passing place in the middle.
    y0, y1, y2, y3 = SIDING_Y
    corridor = ["Ke", "Kw", b.node("K1", CORRIDOR, y0), b.node("K2", CORRIDOR, (y1 + y2) / 2)]
    corridor += [b.node("K3", CORRIDOR, y3), "Kt"]
    b.lane(corridor, NARROW_SPEED, both_ways=True)
    siding = ["K1", b.node("Y1", SIDING, y1), b.node("Y2", SIDING, y2), "K3"]
    b.lane(siding, NARROW_SPEED, both_ways=True, turns=False)
    return b


def _rack(x0: float, x1: float, notches: list[float]) -> list[list[float]]:
    """A rack from x0 to x1 and RACK_Y[0] to RACK_Y[1], with a bay notch in its east face at each y."""
    y_min, y_max = RACK_Y
    ring: list[list[float]] = [[x0, y_min], [x1, y_min]]
    for y in sorted(notches):
        ring += [[x1, y - BAY_WIDTH / 2], [x1 - BAY_DEPTH, y - BAY_WIDTH / 2],
                 [x1 - BAY_DEPTH, y + BAY_WIDTH / 2], [x1, y + BAY_WIDTH / 2]]  # fmt: skip
    ring += [[x1, y_max], [x0, y_max]]
    return [[round(x, 3), round(y, 3)] for x, y in ring]


def keep_outs() -> list[dict[str, Any]]:
    walls = [
        ("wall-south", [[0, 0], [WIDTH, 0], [WIDTH, WALL], [0, WALL]]),
        ("wall-north", [[0, HEIGHT - WALL], [WIDTH, HEIGHT - WALL], [WIDTH, HEIGHT], [0, HEIGHT]]),
        ("wall-west", [[0, 0], [WALL, 0], [WALL, HEIGHT], [0, HEIGHT]]),
        ("wall-east", [[WIDTH - WALL, 0], [WIDTH, 0], [WIDTH, HEIGHT], [WIDTH - WALL, HEIGHT]]),
    ]
    areas: list[dict[str, Any]] = [{"id": i, "kind": "wall", "polygon": p} for i, p in walls]
    faces = aisle_faces()
    for i, face in enumerate(faces):
        west = face - (FIRST_RACK if i == 0 else RACK_DEEP)
        areas.append({"id": f"R{i}", "kind": "rack", "polygon": _rack(west, face, station_ys())})
    for x in (15.0, 35.0):
        y0 = HEIGHT - WALL - 0.4
        areas.append({"id": f"column-{round(x)}", "kind": "column",
                      "polygon": [[x - 0.2, y0], [x + 0.2, y0], [x + 0.2, y0 + 0.4], [x - 0.2, y0 + 0.4]]})  # fmt: skip
    return areas


def lif_document(
    b: LayoutBuilder, layout_id: str, name: str, description: str, project: str, timestamp: str
) -> dict[str, Any]:
    """A LIF 1.0 file of one layout."""
    return {
        "metaInformation": {
            "projectIdentification": project,
            "creator": "forkfleet",
            "exportTimestamp": timestamp,
            "lifVersion": "1.0.0",
        },
        "layouts": [
            {
                "layoutId": layout_id,
                "layoutName": name,
                "layoutVersion": "2",
                "layoutDescription": description,
                "nodes": list(b.nodes.values()),
                "edges": b.edges,
                "stations": b.stations,
            }
        ],
    }


def lif(timestamp: str = "2026-12-22T00:00:00.00Z") -> dict[str, Any]:
    """The layout, as a LIF 1.0 file."""
    b = _build()
    description = (
        f"50 m x 30 m: {AISLES} one-way aisles, a two-way main aisle, a single-lane corridor with a passing place, "
        f"{len(b.stations)} stations, {len(parking_xs())} parking places"
    )
    return lif_document(b, "warehouse", "reference warehouse, ground floor", description,
                        "forkfleet reference warehouse", timestamp)  # fmt: skip


def site(layout_file: str = "warehouse.lif.json", vehicles: int = 4) -> dict[str, Any]:
    """The site file around the layout: keep-outs and parking (the trucks start there)."""
    return {
        "vehicles": vehicles,
        "layout": layout_file,
        "keep_out": keep_outs(),
        "parking": [f"P{i + 1}" for i in range(len(parking_xs()))],
    }
