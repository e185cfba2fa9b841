"""Route goals on the truck, as pure logic driven by a simulated truck: the controller waits for its grant,
follows its route, never drives past the end of what is granted (a truck whose Wi-Fi dropped stops there), takes
a grant that extends the route, and arrives at the last node as precisely as a free-space goal."""

from __future__ import annotations

import math

import numpy as np

from schemas import Goal, Grant, GrantStep, Pose2D
from services.controller.config import ControllerConfig
from services.controller.goals import GoalTracker
from sim.motors import MotorLimits, MotorState, motors_step
from sim.plant import kinematics_step

NS = 1_000_000_000


class Truck:
    """A truck closed through the motor model at 10 Hz, with NAV200-level noise."""

    def __init__(self, tracker: GoalTracker, x: float, y: float, theta: float) -> None:
        self.tracker, self.x, self.y, self.theta = tracker, x, y, theta
        self.motors, self.limits = MotorState(), MotorLimits()
        self.rng = np.random.default_rng(0)
        self.k = 0
        self.statuses: list[str] = []
        self.modes: list[str] = []
        self.reasons: list[str] = []

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds * 10)):
            self.k += 1
            now = self.k * NS // 10 + NS
            pose = Pose2D(stamp=now, x=self.x + self.rng.normal(0.0, 0.008), y=self.y + self.rng.normal(0.0, 0.008),
                          theta=math.remainder(self.theta + self.rng.normal(0.0, 0.0017), math.tau), quality=100,
                          reflectors=6, source="sim")  # fmt: skip
            out, statuses = self.tracker.on_pose(pose, now, (float(self.motors.v), float(self.motors.delta)))
            self.modes.append(out.mode)
            if out.reason:
                self.reasons.append(out.reason)
            self.statuses += [s.state for s in statuses]
            for _ in range(10):
                self.motors = motors_step(self.motors, out.v, out.delta, self.limits)
                self.x, self.y, self.theta = (
                    float(v)
                    for v in kinematics_step(self.x, self.y, self.theta, self.motors.v, self.motors.delta, 0.01)
                )

    @property
    def speed(self) -> float:
        return float(self.motors.v)


def grant(granted: int, revision: str = "g1.1", reason: str = "") -> Grant:
    """A straight route east along y = 0, from x = 0 to x = 12 in four steps of 3 m."""
    steps = [GrantStep(edge=f"E{i}", node=f"N{i + 1}", x=3.0 * (i + 1), y=0.0, heading=0.0, max_speed=1.0)
             for i in range(4)]  # fmt: skip
    return Grant(stamp=NS, vehicle="f1", goal_id="g1", revision=revision, start="N0", start_x=0.0, start_y=0.0,
                 steps=steps, granted=granted, reason=reason)  # fmt: skip


def route_goal() -> tuple[GoalTracker, Truck]:
    tracker = GoalTracker(ControllerConfig(vehicle="f1", controller="robust"))
    goal = Goal(stamp=NS, goal_id="g1", vehicle="f1", x=12.0, y=0.0, theta=0.0, node="N4", timeout=600.0)
    reply, _ = tracker.submit(goal, NS)
    assert reply.accepted
    return tracker, Truck(tracker, 0.0, 0.0, 0.0)


def test_a_route_goal_waits_for_its_grant_and_never_drives_past_its_end() -> None:
    tracker, truck = route_goal()
    truck.run(3.0)
    assert abs(truck.x) < 0.05 and set(truck.modes) == {"route"}  # nothing granted: it stands
    assert tracker.on_grant(grant(2, reason="waiting for forklift-2 at N3")) is None
    truck.run(30.0)
    assert 5.8 < truck.x <= 6.0 + 0.08 and abs(truck.speed) < 1e-3  # at the grant's end (x = 6), not beyond
    assert any("waiting for forklift-2 at N3" in r for r in truck.reasons), truck.reasons
    assert truck.statuses == []  # neither aborted as a stall nor reached
    truck.run(60.0)  # a Wi-Fi drop: no grant comes for a minute, the truck stays where its grant ends
    assert truck.x <= 6.08 and "aborted" not in truck.statuses


def test_a_grant_that_extends_the_route_drives_on_and_the_arrival_is_precise() -> None:
    tracker, truck = route_goal()
    tracker.on_grant(grant(1))
    truck.run(12.0)
    assert tracker.on_grant(grant(4)) is None
    truck.run(40.0)
    assert "succeeded" in truck.statuses
    assert math.hypot(truck.x - 12.0, truck.y) < 0.03 and abs(truck.theta) < 0.02


def test_a_grant_that_changes_the_route_behind_the_truck_is_refused() -> None:
    tracker, truck = route_goal()
    tracker.on_grant(grant(2))
    truck.run(15.0)
    changed = grant(3, revision="g1.2")
    changed.steps[0] = GrantStep(edge="X", node="N1", x=3.0, y=1.0, heading=0.3, max_speed=1.0)
    assert tracker.on_grant(changed) is not None
    assert tracker.on_grant(grant(1, revision="g1.1").model_copy(update={"goal_id": "other"})) is not None


def test_a_route_goal_to_the_node_the_truck_stands_on_succeeds_on_its_empty_grant() -> None:
    """Sent to the station it is docked at: the route has no edge, and its grant no step. It used to be taken for
    "no route yet", and the goal stood active until its timeout."""
    tracker = GoalTracker(ControllerConfig(vehicle="f1", controller="robust"))
    goal = Goal(stamp=NS, goal_id="g1", vehicle="f1", x=3.0, y=1.0, theta=0.0, node="N0", timeout=600.0)
    assert tracker.submit(goal, NS)[0].accepted
    truck = Truck(tracker, 3.0, 1.0, 0.0)
    empty = Grant(stamp=NS, vehicle="f1", goal_id="g1", revision="g1.1", start="N0", start_x=3.0, start_y=1.0,
                  steps=[], granted=0)  # fmt: skip
    assert tracker.on_grant(empty) is None
    truck.run(5.0)
    assert truck.statuses == ["succeeded"]
