"""Turning on the spot, as a truck with one rear drive-and-steer wheel does it: the wheel at its lock δ_max, the
front axle's middle (the reference point) moving on a circle of radius R = l / tan δ_max around the centre of
rotation (0.11 m for the paper's truck), the heading turning at v sin δ_max / l.

So a turn by Δ that starts on a node ends R·(sin Δ, 1 − cos Δ) away from it (in the truck's frame at the start).
Stopping ``pre_stop(Δ) = R tan(|Δ| / 2)`` short of the node puts the truck exactly on the next edge's line after
the turn (``R tan(|Δ|/2)`` along it). The route follower turns that way, and traffic control's turning areas are
the footprints along that very motion, so what the truck does and what it holds are the same thing. Pure.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

MAX_TURN = math.radians(100.0)
"""Turns on the spot further than this are not planned: a U-turn ends 2R off the line whatever the truck does."""


def turning_radius(wheelbase: float, delta_max: float) -> float:
    """R: how far the reference point is from the centre of rotation at full lock."""
    return wheelbase / math.tan(delta_max)


def pre_stop(angle: float, radius: float) -> float:
    """m short of the node to stop before turning by ``angle``, so that the turn ends on the next edge's line."""
    return radius * math.tan(min(abs(angle), MAX_TURN) / 2.0)


def pivot_poses(
    x: float, y: float, heading: float, angle: float, radius: float, samples: int
) -> Iterator[tuple[float, float, float]]:
    """The poses of a turn by ``angle`` (> 0: counter-clockwise) starting at (x, y, heading), ``samples`` + 1 of them
    from start to end."""
    side = 1.0 if angle > 0 else -1.0
    cx, cy = x - side * radius * math.sin(heading), y + side * radius * math.cos(heading)
    rx, ry = x - cx, y - cy
    for k in range(samples + 1):
        a = angle * k / samples
        c, s = math.cos(a), math.sin(a)
        yield cx + c * rx - s * ry, cy + s * rx + c * ry, heading + a


def turn_start(node_x: float, node_y: float, heading: float, angle: float, radius: float) -> tuple[float, float]:
    """Where a truck arriving on a node in ``heading`` stops to turn by ``angle``."""
    d = pre_stop(angle, radius)
    return node_x - d * math.cos(heading), node_y - d * math.sin(heading)
