"""Driving a route edge by edge, never past the end of the grant: path following along each straight edge (pure
pursuit in the direction of travel, forwards or reversing), through nodes where the heading carries on without
stopping, a stop and a turn on the spot where it changes (``services.common.pivot``: stopped short of the node
so that the turn ends on the next edge's line), and the hand-over to the goal's controller for the precise
arrival on the last node. Pure: ``follow(state, pose, wheel, route, granted, params) -> (state, command)``.

The speed is planned to stop at the next stop point — a turn, a reversal, the end of the grant, the arrival —
with ``braking``: a truck whose grant is not extended stands on its last granted node, and a truck that finds
itself past it (pushed, slipping) is stopped at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

from services.common.pivot import pre_stop, turning_radius

Phase = Literal["start", "turn", "unwind", "drive", "arrive"]


@dataclass(frozen=True)
class RoutePath:
    """A route's geometry as the truck drives it (from its grant)."""

    points: tuple[tuple[float, float], ...]
    """The nodes of steps 0…n, m."""
    headings: tuple[float, ...]
    """The body's heading on step k (index k − 1), rad."""
    reverse: tuple[bool, ...]
    speeds: tuple[float, ...]
    """The speed limit of step k, m/s."""
    turns: tuple[float, ...]
    """rad turned on the spot before step k (on its start node)."""
    final_turn: float = 0.0

    @property
    def n(self) -> int:
        return len(self.headings)

    @property
    def final_heading(self) -> float:
        return math.remainder(self.headings[-1] + self.final_turn, math.tau)

    def length(self, k: int) -> float:
        (x0, y0), (x1, y1) = self.points[k - 1], self.points[k]
        return math.hypot(x1 - x0, y1 - y0)

    def direction(self, k: int) -> float:
        (x0, y0), (x1, y1) = self.points[k - 1], self.points[k]
        return math.atan2(y1 - y0, x1 - x0)

    def stops_after(self, k: int) -> bool:
        """Whether the truck stops on step k's end node (a turn, a reversal, or the end)."""
        if k >= self.n:
            return True
        if self.turns[k] != 0.0:
            return True
        return self.reverse[k] != self.reverse[k - 1]


@dataclass(frozen=True)
class FollowParams:
    wheelbase: float = 1.2
    delta_max: float = 1.48
    braking: float = 0.5
    """m/s² the speed profile plans with (the truck brakes at twice that)."""
    lookahead: float = 0.8
    """m: the pure-pursuit point's least distance ahead ..."""
    lookahead_gain: float = 1.0
    """... and its growth with speed, s."""
    creep: float = 0.03
    stop_tolerance: float = 0.02
    """m: at a stop point within this, the truck is there."""
    overshoot: float = 0.08
    """m past the end of the grant at which the truck is stopped at once."""
    turn_tolerance: float = 0.012
    turn_gain: float = 2.5
    """Wheel speed while turning: this × the heading still to turn, m/s per rad, at most ``turn_speed``."""
    turn_speed: float = 1.0
    lock_share: float = 0.97
    """The turn drives once the wheel is past this share of the lock."""
    unwind_tolerance: float = 0.3
    """rad: after a turn the truck stands until its wheel is this close to straight (and drives on slowly, the
    speed scaled by how far the wheel still is from the angle asked for)."""
    arrival_distance: float = 1.5
    """m before the last node at which the goal's controller takes over."""
    steer_band: float = 0.9
    """The speed is scaled by 1 − |δ wanted − δ wheel| / this band (at least a quarter)."""


@dataclass(frozen=True)
class FollowState:
    step: int = 1
    phase: Phase = "start"
    turn_to: float = 0.0
    """The heading a turn ends in."""
    turn_sign: float = 1.0
    then: Phase = "drive"
    """What follows the turn: driving on, or (the last node's turn) the arrival."""


@dataclass(frozen=True)
class FollowCommand:
    v: float
    delta: float
    waiting: bool = False
    """Standing at the end of the grant."""
    arrive: bool = False
    """The goal's controller takes over from here."""
    overrun: bool = False
    """Past the end of the grant: stopped."""


def _frame(theta: float, reverse: bool) -> float:
    return theta + math.pi if reverse else theta


def _run_end(path: RoutePath, k: int, granted: int) -> int:
    """The node the truck drives to without stopping from step k: the first that stops it, or the grant's end."""
    j = k
    while j < granted and not path.stops_after(j):
        j += 1
    return min(j, granted)


def _along_to(path: RoutePath, k: int, j: int, x: float, y: float) -> float:
    """m along the path from (x, y) (on step k) to node j."""
    (x1, y1) = path.points[k]
    d = path.direction(k)
    rest = (x1 - x) * math.cos(d) + (y1 - y) * math.sin(d)
    return rest + sum(path.length(i) for i in range(k + 1, j + 1))


def _turn(state: FollowState, theta: float, wheel: float, p: FollowParams) -> tuple[FollowState, FollowCommand]:
    error = math.remainder(state.turn_to - theta, math.tau)
    if abs(error) <= p.turn_tolerance or error * state.turn_sign < -p.turn_tolerance:
        return replace(state, phase="unwind"), FollowCommand(0.0, 0.0)
    lock = -state.turn_sign * p.delta_max
    if wheel * (-state.turn_sign) < p.lock_share * p.delta_max:
        return state, FollowCommand(0.0, lock)  # the wheel swings to the lock first, the truck standing
    arc = p.wheelbase * abs(error) / math.sin(p.delta_max)
    v = min(p.turn_speed, p.turn_gain * abs(error), math.sqrt(2.0 * p.braking * arc))
    return state, FollowCommand(max(v, p.creep), lock)


ON_PATH = 0.3
"""m from a route's line within which a truck is on it."""


def _where_on(path: RoutePath, x: float, y: float, theta: float, granted: int) -> int | None:
    """The step the truck is on (near its line, between its ends, in its heading), the last such; ``None``."""
    found = None
    for k in range(1, min(granted, path.n) + 1):
        (x0, y0), d = path.points[k - 1], path.direction(k)
        along = (x - x0) * math.cos(d) + (y - y0) * math.sin(d)
        across = -(x - x0) * math.sin(d) + (y - y0) * math.cos(d)
        heading_error = abs(math.remainder(path.headings[k - 1] - theta, math.tau))
        if -ON_PATH <= along <= path.length(k) + ON_PATH and abs(across) <= ON_PATH and heading_error < 0.5:
            found = k
    return found


def follow(
    state: FollowState,
    pose: tuple[float, float, float],
    wheel: float,
    path: RoutePath,
    granted: int,
    params: FollowParams,
) -> tuple[FollowState, FollowCommand]:
    """One sample: ``wheel`` is the steering angle measured, ``granted`` the last step the truck may complete."""
    x, y, theta = pose
    p = params
    if state.phase == "arrive" or path.n == 0:
        return replace(state, phase="arrive"), FollowCommand(0.0, 0.0, arrive=True)
    if state.phase == "start" and math.hypot(x - path.points[0][0], y - path.points[0][1]) > ON_PATH:
        k = _where_on(path, x, y, theta, granted)
        if k is not None:  # a new goal taken over mid-route (its route carries on from the last one's)
            state = FollowState(k, "drive")
    if state.phase == "start":
        error = math.remainder(path.headings[0] - theta, math.tau)
        if abs(error) > p.turn_tolerance * 4 and path.turns[0] != 0.0:
            state = FollowState(1, "turn", path.headings[0], 1.0 if error > 0 else -1.0)
        else:
            state = FollowState(1, "drive")
    if state.phase == "turn":
        return _turn(state, theta, wheel, p)
    if state.phase == "unwind":
        if abs(wheel) > p.unwind_tolerance:
            return state, FollowCommand(0.0, 0.0, waiting=state.step > granted)
        if state.then == "arrive":
            return replace(state, phase="arrive"), FollowCommand(0.0, 0.0, arrive=True)
        state = replace(state, phase="drive")
    k = state.step
    if k > granted:
        return state, FollowCommand(0.0, wheel, waiting=True)
    reverse = path.reverse[k - 1]
    direction = path.direction(k)
    (x0, y0) = path.points[k - 1]
    along = (x - x0) * math.cos(direction) + (y - y0) * math.sin(direction)
    # Through a node where the way carries on: the next step, without slowing.
    while along >= path.length(k) and not path.stops_after(k) and k < granted:
        along -= path.length(k)
        k += 1
        direction = path.direction(k)
        (x0, y0) = path.points[k - 1]
        along = (x - x0) * math.cos(direction) + (y - y0) * math.sin(direction)
    state = replace(state, step=k)
    end = _run_end(path, k, granted)
    angle = path.turns[end] if end < path.n else path.final_turn
    # A turn on the spot starts short of the node along the body's heading (``pivot``): short of it driving
    # forwards, beyond it reversing.
    short = pre_stop(angle, turning_radius(p.wheelbase, p.delta_max)) if angle else 0.0
    short *= math.cos(path.headings[end - 1] - path.direction(end)) if end >= 1 else 1.0
    left = _along_to(path, k, end, x, y) - short
    if end == path.n and not angle and left <= p.arrival_distance:
        return replace(state, phase="arrive"), FollowCommand(0.0, wheel, arrive=True)
    if left < -p.overshoot and end == granted:
        return state, FollowCommand(0.0, wheel, overrun=True)
    if left <= p.stop_tolerance:
        if angle:
            target = path.headings[end] if end < path.n else path.final_heading
            then: Phase = "drive" if end < path.n else "arrive"
            next_step = end + 1 if end < path.n else end
            return FollowState(next_step, "turn", target, 1.0 if angle > 0 else -1.0, then), FollowCommand(0.0, wheel)
        if end < path.n:  # the end of the grant, or a reversal: the next step, standing
            return replace(state, step=end + 1), FollowCommand(0.0, wheel, waiting=end == granted)
    speed = min(path.speeds[k - 1], math.sqrt(2.0 * p.braking * max(left, 0.0)))
    ahead = _along_to(path, k, k, x, y)
    for i in range(k + 1, end + 1):  # slower steps further on in the run: slow down in time for them
        speed = min(speed, math.sqrt(path.speeds[i - 1] ** 2 + 2.0 * p.braking * max(ahead, 0.0)))
        ahead += path.length(i)
    # Pure pursuit to a point ahead on the edge's line, in the frame of travel.
    frame = _frame(theta, reverse)
    reach = max(p.lookahead, p.lookahead_gain * speed)
    gx = x0 + (along + reach) * math.cos(direction)
    gy = y0 + (along + reach) * math.sin(direction)
    alpha = math.remainder(math.atan2(gy - y, gx - x) - frame, math.tau)
    distance = math.hypot(gx - x, gy - y)
    delta_frame = -math.atan(2.0 * p.wheelbase * math.sin(alpha) / max(distance, 0.3))
    delta_frame = max(-p.delta_max, min(p.delta_max, delta_frame))
    wheel_frame = -wheel if reverse else wheel
    speed *= max(0.25, 1.0 - abs(delta_frame - wheel_frame) / p.steer_band)
    speed = max(speed, p.creep) if left > p.stop_tolerance else 0.0
    sign = -1.0 if reverse else 1.0
    return state, FollowCommand(sign * speed, sign * delta_frame)
