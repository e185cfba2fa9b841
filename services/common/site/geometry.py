"""A truck's footprint seen from above and the areas it sweeps: standing on a node, turning on the spot, driving
an edge. Shapely polygons in the map frame, m and rad.

The footprint is the convex hull of the body and the forks (``schemas.vehicle.Geometry``), in the truck's frame
(x forwards towards the forks, y to the left, origin at the reference point, the middle of the front axle):

```
      y
      ^        body                  forks
 rear +-----------------------+------------+ tip
      |                       | front axle |
      |           (wheelbase) o----------->|  x
      |                       |            |
      +-----------------------+------------+
```

Convex, so that two footprints meet exactly when the separating-axis test says so (``sim.bodies``), and a
footprint moved along a straight line sweeps the hull of its two ends.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Point, Polygon

from schemas.vehicle import PAPER_TRUCK, VehicleProfile

FORK_WIDTH = 0.1
"""m: one fork's width (the profile gives the spread between their centre lines)."""


def outline(profile: VehicleProfile = PAPER_TRUCK) -> NDArray[np.float64]:
    """The footprint's corners in the truck's frame, counter-clockwise: (6, 2)."""
    g = profile.geometry
    rear, front, tip = -(g.wheelbase + g.rear_overhang), g.front_overhang, g.front_overhang + g.fork_length
    half_body, half_forks = g.width / 2, min(g.width, g.fork_spread + FORK_WIDTH) / 2
    return np.array(
        [
            (rear, -half_body),
            (front, -half_body),
            (tip, -half_forks),
            (tip, half_forks),
            (front, half_body),
            (rear, half_body),
        ]
    )


def pivot_radius(corners: NDArray[np.float64]) -> float:
    """How far the footprint reaches from the reference point: the radius it sweeps turning on the spot."""
    return float(np.max(np.hypot(corners[:, 0], corners[:, 1])))


def placed(corners: NDArray[np.float64], x: float, y: float, theta: float) -> NDArray[np.float64]:
    """The corners in the map frame for a truck at (x, y, θ)."""
    c, s = math.cos(theta), math.sin(theta)
    rotation = np.array([[c, -s], [s, c]])
    out: NDArray[np.float64] = corners @ rotation.T + np.array([x, y])
    return out


def footprint(corners: NDArray[np.float64], x: float, y: float, theta: float) -> Polygon:
    return Polygon(placed(corners, x, y, theta))


def swept_straight(
    corners: NDArray[np.float64], start: tuple[float, float], end: tuple[float, float], heading: float
) -> Polygon:
    """The area a footprint at a fixed heading sweeps moving from ``start`` to ``end`` (the hull of both ends)."""
    points = np.vstack([placed(corners, *start, heading), placed(corners, *end, heading)])
    hull: Polygon = shapely.convex_hull(shapely.MultiPoint(points))
    return hull


def turn_area(corners: NDArray[np.float64], x: float, y: float, headings: Iterable[float]) -> Polygon:
    """What a truck standing at (x, y) in any of ``headings`` may cover: its footprint when there is one heading;
    the disc its corners sweep turning on the spot when there are several (whichever way round it turns)."""
    angles = {round(h % math.tau, 6) % round(math.tau, 6) for h in headings}
    if not angles:
        raise ValueError("turn_area needs at least one heading")
    if len(angles) == 1:
        return footprint(corners, x, y, angles.pop())
    disc: Polygon = Point(x, y).buffer(pivot_radius(corners), quad_segs=16)
    return disc


def grown(area: Polygon, margin: float) -> Polygon:
    """``area`` grown by ``margin`` on every side (mitred corners: the shape stays close to the truck's)."""
    if margin <= 0.0:
        return area
    result: Polygon = area.buffer(margin, join_style="mitre", mitre_limit=2.0)
    return result
