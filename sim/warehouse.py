"""forkfleet's reference warehouse: a small real site, 50 m × 30 m, written as a LIF 1.0 layout and a site file.

```
 y=30 +---------------------------------------------------------------------+ wall
      | top aisle: one lane both ways ======= passing place ======= (0.8 m/s)|
      |  |  |   [ rack R3 .......................................... ]  |  |  |
      |  |  |      A2 one way west  <  <  <  stations on R2's face  <  |  |  |
      |  |  |   [ rack R2 ###################################### ]     |  |  |
      |  |  |      A1 one way east  >  >  >  stations on R1's face  >  |  |  |
      |  |  |   [ rack R1 ###################################### ]     |  |  |
      |  west  main aisle, two lanes: west <  <  <  <  <  <  <  <  east   |  |
      |  cross       east >  >  >  >  >  >  >  >  >  >  >  >  >  >  cross |  |
      |  aisle       parking P1 … P12 on spurs off the eastbound lane      |  |
 y=0  +---------------------------------------------------------------------+
```

Stations are docked forks first, from a spur off the lane, and left in reverse: the truck turns on the spot on the
lane node, drives in, picks, backs out and turns back. The geometry follows the paper's truck (3.15 m with its
forks, 1.1 m wide, turning on the spot within 1.74 m): a truck docked at a station leaves the lane in front of it
free, each rack face has a station every 2.8 m, and the cross aisles' lanes are far enough from the racks and
walls for a truck to turn on them. Pure: ``lif()`` and ``site()`` return the JSON objects.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

from schemas.vehicle import PAPER_TRUCK

VEHICLE_TYPE = PAPER_TRUCK.name
WIDTH, HEIGHT, WALL = 50.0, 30.0, 0.3
RACK_X = (9.0, 41.0)
"""The racks' west and east ends."""
LANE_FROM_FACE = 3.3
"""m from a station's rack face to the lane in front of it: a docked truck (2.05 m from the face) leaves the
lane's swept band clear by more than the clearance."""
DOCK_FROM_FACE = 0.4
"""m from the rack face to a docked truck's reference point (the fork carriage 5 cm from the face)."""
STATION_PITCH = 2.8
BAY_WIDTH, BAY_DEPTH = 1.3, 1.2
"""The notch in a rack where a docked truck's forks go (wider than the body where the forks meet it)."""
LANE_SPEED, SPUR_SPEED, NARROW_SPEED = 1.0, 0.5, 0.8
# Lanes (y of the horizontal ones, x of the vertical ones).
MAIN_EAST, MAIN_WEST = 4.9, 6.7
RACKS = (("R1", 7.7, 10.1), ("R2", 15.3, 17.7), ("R3", 22.9, 25.3))
"""Rack rows: id, south face y, north face y (double deep racks, 2.4 m)."""
A1, A2 = RACKS[0][2] + LANE_FROM_FACE, RACKS[1][2] + LANE_FROM_FACE
"""The one-way aisles' lanes, in front of R1's and R2's north faces."""
TOP = 27.1
SIDING = 28.7
SIDING_X = (16.0, 25.0, 27.0, 36.0)
"""The passing place: the siding leaves the top lane at the first x, runs along y = SIDING between the middle two,
and joins it again at the last (slopes of 10°, driven through without a turn; no turning on it)."""
WEST_SOUTH, WEST_NORTH = 2.6, 5.7
EAST_NORTH, EAST_SOUTH = 44.2, 47.3
"""The cross aisles' lanes: a truck turning on the inner one (to dock at a rack's end) leaves the outer one free."""
PARKING_WALL_GAP = 0.2
"""m between a parked truck's fork tips and the south wall."""


@dataclass
class _Builder:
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
        self, a: str, b: str, speed: float, reverse: bool = False, turn_start: bool = True, turn_end: bool = True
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
                        "rotationAtStartNodeAllowed": "BOTH" if turn_start else "NONE",
                        "rotationAtEndNodeAllowed": "BOTH" if turn_end else "NONE",
                        "maxSpeed": speed,
                    }
                ],
            }
        )

    def lane(self, ids: list[str], speed: float, both_ways: bool = False) -> None:
        for a, b in itertools.pairwise(ids):
            self.edge(a, b, speed)
            if both_ways:
                self.edge(b, a, speed)

    def spur(self, lane_node: str, dock: str, station: str | None, name: str) -> None:
        """In forks first, out in reverse; no turning on the dock itself."""
        self.edge(lane_node, dock, SPUR_SPEED, turn_end=False)
        self.edge(dock, lane_node, SPUR_SPEED, reverse=True, turn_start=False)
        if station is not None:
            x, y = self.nodes[dock]["nodePosition"]["x"], self.nodes[dock]["nodePosition"]["y"]
            theta = self.nodes[dock]["vehicleTypeNodeProperties"][0]["theta"]
            self.stations.append(
                {
                    "stationId": station,
                    "interactionNodeIds": [dock],
                    "stationName": name,
                    "stationPosition": {"x": x + math.cos(theta), "y": y + math.sin(theta), "theta": theta},
                }
            )


STATIONS_PER_FACE = 11
"""Bays on a rack face, centred on it (clear of the bays in the rack's ends)."""
PARKING = 12


def _station_xs() -> list[float]:
    middle = (RACK_X[0] + RACK_X[1]) / 2
    return [round(middle + (i - (STATIONS_PER_FACE - 1) / 2) * STATION_PITCH, 3) for i in range(STATIONS_PER_FACE)]


def _parking_xs() -> list[float]:
    return [round(RACK_X[0] + STATION_PITCH / 2 + i * STATION_PITCH, 3) for i in range(PARKING)]


def _column(b: _Builder, x: float, prefix: str, ys: list[float]) -> list[str]:
    return [b.node(f"{prefix}{round(y * 10):03d}", x, y) for y in sorted(set(ys))]


def _build() -> _Builder:
    b = _Builder()
    xs = _station_xs()
    cross_ys = [MAIN_EAST, MAIN_WEST, A1, A2, TOP] + [(lo + hi) / 2 for _, lo, hi in RACKS]
    # The east side's southbound lane ends at the main aisle's westbound lane (nothing goes on east below it).
    cross = {
        x: _column(b, x, prefix, [y for y in cross_ys if not (x == EAST_SOUTH and y == MAIN_EAST)])
        for x, prefix in ((WEST_SOUTH, "WS"), (WEST_NORTH, "WN"), (EAST_NORTH, "EN"), (EAST_SOUTH, "ES"))
    }

    def at(x: float, y: float) -> str:
        return next(nid for nid in cross[x] if abs(b.nodes[nid]["nodePosition"]["y"] - y) < 1e-6)

    # The cross aisles: two lanes each, one each way.
    b.lane(list(reversed(cross[WEST_SOUTH])), LANE_SPEED)
    b.lane(cross[WEST_NORTH], LANE_SPEED)
    b.lane(cross[EAST_NORTH], LANE_SPEED)
    b.lane(list(reversed(cross[EAST_SOUTH])), LANE_SPEED)

    # The main aisle: eastbound (parking spurs off it) and westbound.
    east = [at(WEST_SOUTH, MAIN_EAST), at(WEST_NORTH, MAIN_EAST)]
    for i, x in enumerate(_parking_xs()):
        lane = b.node(f"M{i + 1:02d}", x, MAIN_EAST)
        east.append(lane)
        park_y = WALL + PARKING_WALL_GAP + PAPER_TRUCK.geometry.front_overhang + PAPER_TRUCK.geometry.fork_length
        dock = b.node(f"P{i + 1}", x, park_y, -math.pi / 2, name=f"parking {i + 1}")
        b.spur(lane, dock, None, "")
    east.append(at(EAST_NORTH, MAIN_EAST))
    b.lane(east, LANE_SPEED)
    west = [at(EAST_SOUTH, MAIN_WEST), at(EAST_NORTH, MAIN_WEST), at(WEST_NORTH, MAIN_WEST), at(WEST_SOUTH, MAIN_WEST)]
    b.lane(west, LANE_SPEED)

    # The one-way aisles, stations on the rack face south of each.
    for aisle, y, rack, face, eastward in (("A", A1, "R1", RACKS[0][2], True), ("B", A2, "R2", RACKS[1][2], False)):
        aisle_lane = [at(WEST_SOUTH, y), at(WEST_NORTH, y)]
        for i, x in enumerate(xs):
            node = b.node(f"{aisle}{i + 1:02d}", x, y)
            aisle_lane.append(node)
            dock = b.node(f"{aisle}{i + 1:02d}D", x, face + DOCK_FROM_FACE, -math.pi / 2)
            b.spur(node, dock, f"S-{aisle}{i + 1:02d}", f"{rack} face, bay {i + 1}")
        aisle_lane += [at(EAST_NORTH, y), at(EAST_SOUTH, y)]
        b.lane(aisle_lane if eastward else list(reversed(aisle_lane)), LANE_SPEED)

    # Rack-end stations, docked from the cross aisles' inner lanes.
    for rack, lo, hi in RACKS:
        y = (lo + hi) / 2
        for side, lane_x, face_x, theta in (("W", WEST_NORTH, RACK_X[0], 0.0), ("E", EAST_NORTH, RACK_X[1], math.pi)):
            dock = b.node(f"{rack}{side}D", face_x - math.cos(theta) * DOCK_FROM_FACE, y, theta)
            b.spur(at(lane_x, y), dock, f"S-{rack}{side}", f"{rack} {'west' if side == 'W' else 'east'} end")

    # The top aisle: one lane both ways, with a passing place in the middle.
    x0, x1, x2, x3 = SIDING_X
    top = [at(WEST_SOUTH, TOP), at(WEST_NORTH, TOP)]
    top += [b.node(f"T{round(x):02d}", x, TOP) for x in (10.0, x0, (x1 + x2) / 2, x3, 40.0)]
    top += [at(EAST_NORTH, TOP), at(EAST_SOUTH, TOP)]
    b.lane(top, NARROW_SPEED, both_ways=True)
    siding = [f"T{round(x0):02d}", b.node("Y1", x1, SIDING), b.node("Y2", x2, SIDING), f"T{round(x3):02d}"]
    for a, c in itertools.pairwise(siding):
        for u, v in ((a, c), (c, a)):
            b.edge(u, v, NARROW_SPEED, turn_start=False, turn_end=False)
    return b


def _rack_polygon(lo: float, hi: float, notches: list[tuple[str, float]]) -> list[list[float]]:
    """A rack row from RACK_X[0] to RACK_X[1], with a bay notch for each (face, x) on its north face or its ends."""
    x_min, x_max = RACK_X
    north = sorted(x for face, x in notches if face == "N")
    ring: list[list[float]] = [[x_min, lo], [x_max, lo]]
    mid = (lo + hi) / 2
    if any(face == "E" for face, _ in notches):
        ring += [
            [x_max, mid - BAY_WIDTH / 2],
            [x_max - BAY_DEPTH, mid - BAY_WIDTH / 2],
            [x_max - BAY_DEPTH, mid + BAY_WIDTH / 2],
            [x_max, mid + BAY_WIDTH / 2],
        ]
    ring.append([x_max, hi])
    for x in reversed(north):
        ring += [
            [x + BAY_WIDTH / 2, hi],
            [x + BAY_WIDTH / 2, hi - BAY_DEPTH],
            [x - BAY_WIDTH / 2, hi - BAY_DEPTH],
            [x - BAY_WIDTH / 2, hi],
        ]
    ring.append([x_min, hi])
    if any(face == "W" for face, _ in notches):
        ring += [
            [x_min, mid + BAY_WIDTH / 2],
            [x_min + BAY_DEPTH, mid + BAY_WIDTH / 2],
            [x_min + BAY_DEPTH, mid - BAY_WIDTH / 2],
            [x_min, mid - BAY_WIDTH / 2],
        ]
    return [[round(x, 3), round(y, 3)] for x, y in ring]


def keep_outs() -> list[dict[str, Any]]:
    xs = _station_xs()
    areas: list[dict[str, Any]] = [
        {"id": "wall-south", "kind": "wall", "polygon": [[0, 0], [WIDTH, 0], [WIDTH, WALL], [0, WALL]]},
        {
            "id": "wall-north",
            "kind": "wall",
            "polygon": [[0, HEIGHT - WALL], [WIDTH, HEIGHT - WALL], [WIDTH, HEIGHT], [0, HEIGHT]],
        },
        {"id": "wall-west", "kind": "wall", "polygon": [[0, 0], [WALL, 0], [WALL, HEIGHT], [0, HEIGHT]]},
        {
            "id": "wall-east",
            "kind": "wall",
            "polygon": [[WIDTH - WALL, 0], [WIDTH, 0], [WIDTH, HEIGHT], [WIDTH - WALL, HEIGHT]],
        },
    ]
    for rack, lo, hi in RACKS:
        notches = [("W", 0.0), ("E", 0.0)]
        if rack in ("R1", "R2"):
            notches += [("N", x) for x in xs]
        areas.append({"id": rack, "kind": "rack", "polygon": _rack_polygon(lo, hi, notches)})
    for x in (10.0, 40.0):
        y0 = HEIGHT - WALL - 0.4
        areas.append(
            {
                "id": f"column-{round(x)}",
                "kind": "column",
                "polygon": [[x - 0.2, y0], [x + 0.2, y0], [x + 0.2, y0 + 0.4], [x - 0.2, y0 + 0.4]],
            }
        )
    return areas


def lif(timestamp: str = "2026-12-22T00:00:00.00Z") -> dict[str, Any]:
    """The layout, as a LIF 1.0 file."""
    b = _build()
    return {
        "metaInformation": {
            "projectIdentification": "forkfleet reference warehouse",
            "creator": "forkfleet",
            "exportTimestamp": timestamp,
            "lifVersion": "1.0.0",
        },
        "layouts": [
            {
                "layoutId": "warehouse",
                "layoutName": "reference warehouse, ground floor",
                "layoutVersion": "1",
                "layoutDescription": "50 m x 30 m: three rack rows, one-way and two-way aisles, a single-lane "
                "aisle with a passing place, 28 stations, 12 parking places",
                "nodes": list(b.nodes.values()),
                "edges": b.edges,
                "stations": b.stations,
            }
        ],
    }


def site(layout_file: str = "warehouse.lif.json", vehicles: int = 4) -> dict[str, Any]:
    """The site file around the layout: keep-outs and parking (the trucks start there)."""
    return {
        "vehicles": vehicles,
        "layout": layout_file,
        "keep_out": keep_outs(),
        "parking": [f"P{i + 1}" for i in range(PARKING)],
    }
