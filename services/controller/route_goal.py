"""A goal driven along a route: the route and how far it is granted (from the dispatcher's grants), the route
follower until the last node is near, then the goal's own controller (``robust`` by default) for the precise
arrival. One pure sample function, used by the controller service's goal tracker and by the fast simulation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from schemas.traffic import Grant
from services.controller.command import Command, Goal2D, Odometry
from services.controller.controllers import controller
from services.controller.params import ControlParams
from services.controller.route import FollowParams, FollowState, RoutePath, follow


@dataclass(frozen=True)
class RouteSample:
    v: float
    delta: float
    phase: str
    """``waiting`` (for its route or grant), ``route`` (following it), ``arrival`` (the goal's controller),
    ``overrun`` (stopped past its grant)."""
    command: Command | None = None
    """The goal's controller's command, during the arrival."""


@dataclass
class RouteRun:
    revision: str = ""
    path: RoutePath | None = None
    granted: int = 0
    follow: FollowState = field(default_factory=FollowState)
    arrival: Any = None
    """The goal's controller's memory, once it has taken over."""

    def grant(self, revision: str, path: RoutePath, granted: int) -> str | None:
        """Take a grant; the reason it is refused, or ``None``. A grant of the same route only grows; a new
        revision must keep every step up to the one being driven (a re-route changes only what lies ahead)."""
        if revision == self.revision and self.path is not None:
            if path != self.path:
                return f"grant {revision} changes its route"
            self.granted = max(self.granted, min(granted, path.n))
            return None
        if self.path is not None:
            keep = min(self.follow.step, self.granted)
            same = path.points[: keep + 1] == self.path.points[: keep + 1] and (
                path.headings[:keep] == self.path.headings[:keep]
            )
            if not same or granted < min(self.granted, path.n):
                return f"grant {revision} does not carry on from where the truck is"
        self.revision, self.path, self.granted = revision, path, min(granted, path.n)
        return None


def route_sample(
    run: RouteRun,
    pose: tuple[float, float, float],
    odometry: Odometry | None,
    goal: Goal2D,
    params: ControlParams,
    follow_params: FollowParams,
    dt: float,
    held_delta: float,
) -> RouteSample:
    """One sample of a route goal (``run`` is updated in place)."""
    if run.path is None:
        return RouteSample(0.0, held_delta, "waiting")
    if run.arrival is None:
        wheel = float(odometry[1]) if odometry is not None else held_delta
        run.follow, cmd = follow(run.follow, pose, wheel, run.path, run.granted, follow_params)
        if not cmd.arrive:
            phase = "overrun" if cmd.overrun else "waiting" if cmd.waiting else "route"
            return RouteSample(cmd.v, cmd.delta, phase)
        run.arrival = controller(params.controller).initial_state(())
    # The route's last node in the heading the route arrives in (its grant says both): the goal gives the tolerance.
    x, y = run.path.points[-1] if run.path.n else (goal.x, goal.y)
    target = Goal2D(x, y, run.path.final_heading if run.path.n else goal.theta, goal.tolerance)
    law = controller(params.controller)
    run.arrival, command = law.step(run.arrival, pose, target, params, dt, odometry)
    return RouteSample(float(command.v), float(command.delta), "arrival", command)


def path_of(grant: Grant) -> RoutePath:
    """The route a grant describes, as the follower drives it."""
    points = ((grant.start_x, grant.start_y), *((s.x, s.y) for s in grant.steps))
    return RoutePath(
        points=points,
        headings=tuple(s.heading for s in grant.steps),
        reverse=tuple(s.reverse for s in grant.steps),
        speeds=tuple(s.max_speed for s in grant.steps),
        turns=tuple(s.turn for s in grant.steps),
        final_turn=grant.final_turn,
    )
