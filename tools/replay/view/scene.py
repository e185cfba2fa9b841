"""What the map shows and in which colours: the truck's footprint, its steered rear wheel, goal markers, the
colours of trucks, modes and goal outcomes. Pure geometry (numpy), no Rerun calls.

Frames: the map is x east, y north, z up (SI units). A truck's own frame has its origin at the pose the NAV200
reports (the point the paper's kinematics move: the middle of the non-steered front axle), x forward, the rear
drive-and-steer wheel ``wheelbase`` behind the origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from schemas.vehicle import PAPER_TRUCK, VehicleProfile

Colour = tuple[int, int, int]
TRUCK_COLOURS: tuple[Colour, ...] = (
    (60, 130, 245),
    (245, 140, 30),
    (150, 90, 215),
    (30, 170, 160),
    (220, 70, 130),
    (120, 150, 40),
)
MODE_COLOURS: dict[str, Colour] = {
    "global": (70, 140, 250),
    "local": (250, 150, 40),
    "staging": (170, 100, 230),
    "settled": (50, 190, 90),
    "stopped": (150, 150, 150),
}
GOAL_COLOURS: dict[str, Colour] = {
    "accepted": (240, 190, 20),
    "active": (240, 190, 20),
    "succeeded": (40, 190, 80),
    "aborted": (225, 55, 55),
    "canceled": (225, 55, 55),
}
TRUTH_COLOUR: Colour = (110, 110, 110)
WHEEL_COLOUR: Colour = (35, 35, 35)

Z_PATH, Z_TRUCK, Z_GOAL = 0.01, 0.2, 0.6
"""Heights that order the map drawn from above: paths under trucks, goals over them."""


def truck_colour(index: int) -> Colour:
    return TRUCK_COLOURS[index % len(TRUCK_COLOURS)]


_PAPER = PAPER_TRUCK.geometry


@dataclass(frozen=True)
class Footprint:
    """A counterbalance forklift seen from above, in its own frame (m)."""

    wheelbase: float = _PAPER.wheelbase
    rear_overhang: float = _PAPER.rear_overhang
    """Body beyond the rear wheel."""
    front_overhang: float = _PAPER.front_overhang
    """Body ahead of the front axle, to the fork carriage."""
    width: float = _PAPER.width
    fork_length: float = _PAPER.fork_length
    fork_spread: float = _PAPER.fork_spread
    wheel_size: tuple[float, float] = (_PAPER.wheel_length, _PAPER.wheel_width)

    @classmethod
    def of(cls, profile: VehicleProfile) -> Footprint:
        """The footprint of the truck a profile describes."""
        g = profile.geometry
        return cls(g.wheelbase, g.rear_overhang, g.front_overhang, g.width, g.fork_length, g.fork_spread,
                   (g.wheel_length, g.wheel_width))  # fmt: skip

    def body(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(centre, half sizes) of the body box."""
        back, front = -self.wheelbase - self.rear_overhang, self.front_overhang
        return ((back + front) / 2, 0.0, Z_TRUCK), ((front - back) / 2, self.width / 2, 0.15)

    def forks(self) -> tuple[list[tuple[float, float, float]], tuple[float, float, float]]:
        """(centres, half sizes) of the two forks."""
        x = self.front_overhang + self.fork_length / 2
        return [(x, side * self.fork_spread / 2, Z_TRUCK) for side in (-1, 1)], (self.fork_length / 2, 0.05, 0.03)

    def wheel_half_size(self) -> tuple[float, float, float]:
        return self.wheel_size[0] / 2, self.wheel_size[1] / 2, 0.05

    @property
    def wheel_height(self) -> float:
        """Drawn above the body, so that the map from above shows how it is steered."""
        return Z_TRUCK + 0.25


def yaw_quaternions(theta: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of rotations by ``theta`` about z, one row per angle."""
    half = np.asarray(theta, dtype=np.float64) / 2
    out = np.zeros((len(half), 4), dtype=np.float32)
    out[:, 2], out[:, 3] = np.sin(half), np.cos(half)
    return out


def circle(x: float, y: float, radius: float, z: float = Z_GOAL, segments: int = 48) -> np.ndarray:
    angles = np.linspace(0.0, 2 * math.pi, segments + 1)
    return np.stack([x + radius * np.cos(angles), y + radius * np.sin(angles), np.full_like(angles, z)], axis=1)


def goal_marker(
    x: float, y: float, theta: float, tolerance_position: float, tolerance_heading: float
) -> list[np.ndarray]:
    """Line strips of a goal: the position tolerance as a circle, the heading as an arrow, the heading tolerance
    as a wedge either side of it (drawn at least 0.8 m long, so that it shows at any tolerance)."""
    length = max(0.8, 2.5 * tolerance_position)
    strips = [circle(x, y, tolerance_position)]
    tip = (x + length * math.cos(theta), y + length * math.sin(theta))
    strips.append(np.array([(x, y, Z_GOAL), (*tip, Z_GOAL)]))
    for side in (-1.0, 1.0):
        a = theta + side * 0.35
        strips.append(np.array([(*tip, Z_GOAL), (tip[0] - 0.2 * math.cos(a), tip[1] - 0.2 * math.sin(a), Z_GOAL)]))
        edge = theta + side * tolerance_heading
        strips.append(np.array([(x, y, Z_GOAL), (x + length * math.cos(edge), y + length * math.sin(edge), Z_GOAL)]))
    return strips


def mode_runs(modes: list[str]) -> list[tuple[int, int, str]]:
    """(first, last, mode) of each run of equal modes (inclusive indexes)."""
    runs: list[tuple[int, int, str]] = []
    start = 0
    for i in range(1, len(modes) + 1):
        if i == len(modes) or modes[i] != modes[start]:
            runs.append((start, i - 1, modes[start]))
            start = i
    return runs
