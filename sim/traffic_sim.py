"""The fleet in fast simulation: trucks on a site doing random station tasks, in simulated time, with the
dispatcher's traffic control, the controller's route follower and arrival, the plant and the PLC's motor model —
the same code the services run — and bodies that collide, keep-outs and protective fields.

A task is a station: the truck drives there, docks (the goal reached within its tolerance for a second) and
stays ``dwell`` seconds (the forks' work). Tasks come as one seeded stream; a free truck takes the first it may
(its station neither another's destination nor occupied). With ``traffic=False`` (the ghost bound) the trucks are
granted their whole route at once, take the first task of the stream whatever the others do, and pass through
each other: what no traffic control can beat.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from schemas.vehicle import PAPER_TRUCK, VehicleProfile
from services.common.site.geometry import outline
from services.common.site.layout import Site, SiteMap
from services.common.site.resources import ResourceTable, start_nodes
from services.common.site.routes import Motion, NoRoute, Router
from services.controller.command import Goal2D
from services.controller.modes import ControllerKind
from services.controller.params import ControlParams, Options, RobustOptions, gain_set
from services.controller.route import FollowParams
from services.controller.route_goal import RouteRun, path_of, route_sample
from services.dispatcher.traffic.fleet import Destination
from services.dispatcher.traffic.grants import grant_message
from services.dispatcher.traffic.plan import make_plan
from services.dispatcher.traffic.scheduler import POSE_FRESH, Traffic
from sim.bodies import Bodies
from sim.motors import MotorLimits, MotorState, motors_step
from sim.plant import kinematics_step

SUCCESS_DWELL = 1.0
"""s inside the goal's tolerance before it counts as reached (the controller's ``success_dwell``)."""
BUMPER_HOLD = 5.0
"""s a truck that touched something stands before it may move again."""
MOVED = 0.05
"""m a truck must move for it to count as moving (the deadlock check)."""
PARK_AFTER = 5.0
"""s a truck stands with no task it may take before it goes to park."""


@dataclass(frozen=True)
class Incident:
    """Something that happens to one truck at ``at`` s: ``estop`` (it stands, and says so), ``wifi`` (its link
    drops: it drives on what it was granted, and the dispatcher no longer sees it)."""

    truck: str
    at: float
    kind: Literal["estop", "wifi"]


@dataclass(frozen=True)
class FloorConfig:
    site: Site
    profile: VehicleProfile = PAPER_TRUCK
    trucks: int = 8
    seed: int = 0
    duration: float = 1800.0
    dwell: float = 5.0
    traffic: bool = True
    position_noise: float = 0.008
    heading_noise: float = math.radians(0.1)
    tolerance: tuple[float, float] = (0.02, 0.01)
    control_period: float = 0.1
    plant_step: float = 0.01
    stuck_after: float = 60.0
    window: int = 0
    """Tasks a free truck may choose from (0: twice the fleet)."""
    script: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """Per truck, the nodes or stations to go to in turn (instead of the random stream; the tests' hard cases)."""
    incidents: tuple[Incident, ...] = ()
    trace: float = 0.0
    """s between the poses kept in the result's ``trace`` (0: none kept)."""


@dataclass
class FloorResult:
    config: FloorConfig
    tasks: int = 0
    collisions: list[tuple[float, str, str]] = field(default_factory=list)
    field_stops: int = 0
    least_distance: float = math.inf
    deadlocks: int = 0
    longest_unmoved: float = 0.0
    decisions: list[float] = field(default_factory=list)
    counters: dict[str, int] = field(default_factory=dict)
    task_times: list[float] = field(default_factory=list)
    trace: list[tuple[float, NDArray[np.float64], NDArray[np.float64]]] = field(default_factory=list)
    """(time, poses, speeds) every ``trace`` s."""
    arrivals: list[tuple[float, str, str]] = field(default_factory=list)
    """(time, truck, node) of every goal reached."""
    wall_time: float = 0.0

    @property
    def tasks_per_hour(self) -> float:
        return self.tasks * 3600.0 / self.config.duration


@dataclass
class _Truck:
    name: str
    run: RouteRun | None = None
    goal: Goal2D | None = None
    task: str | None = None
    started: float = 0.0
    inside_since: float | None = None
    dwell_until: float | None = None
    held_delta: float = 0.0
    bumper_until: float = -math.inf
    in_field: bool = False
    moved_at: float = 0.0
    moved_from: tuple[float, float] = (0.0, 0.0)
    stuck: bool = False
    idle_since: float = 0.0
    node: str = ""
    """The node its goal is on."""
    script: list[str] = field(default_factory=list)
    incident: str = ""


class FloorSim:
    def __init__(self, config: FloorConfig) -> None:
        self.config = config
        site = config.site
        vt = config.profile.name
        self.map: SiteMap = site.map_for(vt)
        self.table = ResourceTable({vt: self.map}, {vt: config.profile}, site.traffic)
        self.motion = Motion.for_profile(config.profile, site.traffic.rotation_threshold)
        self.router = Router(self.map, self.motion)
        self.traffic = Traffic(self.table, {vt: self.map}, {vt: self.router})
        names = [f"forklift-{i + 1}" for i in range(config.trucks)]
        starts = start_nodes(self.table, self.map, names, site.file.start_nodes or self._docks(names))
        corners = outline(config.profile)
        self.trucks = [_Truck(n, script=list(config.script.get(n, ()))) for n in names]
        poses = []
        for name in names:
            node = self.map.nodes[starts[name]]
            heading = node.theta if node.theta is not None else self.map.headings(node.id)[0]
            poses.append((node.x, node.y, heading))
            self.traffic.add(name, vt, corners)
        self.pose = np.array(poses, dtype=float)
        self.motor = MotorState(*(np.zeros(config.trucks) for _ in range(4)))
        self.limits = MotorLimits.for_profile(config.profile, config.plant_step)
        self.bodies = Bodies(names, [corners] * config.trucks, site.file.keep_outs())
        self.params = ControlParams(ControllerKind.ROBUST, gain_set("paper-experiment"), Options(), RobustOptions())
        g = config.profile.geometry
        self.follow = FollowParams(wheelbase=g.wheelbase, delta_max=config.profile.steering.delta_max)
        self.rng = np.random.default_rng(config.seed)
        stations = sorted(self.map.stations)
        self._stream_rng = np.random.default_rng(config.seed + 7919)
        self.stations = stations
        self.queue: deque[tuple[str, str]] = deque()
        self._tasks = 0
        self.result = FloorResult(config)

    def _docks(self, names: list[str]) -> dict[str, str]:
        """Mid-shift: the trucks start off the lanes, in the parking places and then at stations."""
        places = [*self.map.parking, *sorted(self.map.station_nodes)]
        return dict(zip(names, places, strict=False))

    # -- tasks -----------------------------------------------------------------------------------------------------
    def _refill(self, size: int) -> None:
        while len(self.queue) < size:
            self._tasks += 1
            station = self.stations[int(self._stream_rng.integers(len(self.stations)))]
            self.queue.append((f"task-{self._tasks}", station))

    def _dispatch(self, truck: _Truck, i: int, now: float) -> None:
        if self.config.script:
            self._scripted(truck, now)
            return
        window = self.config.window or 2 * self.config.trucks
        self._refill(window)
        here = self.traffic.locate(truck.name)
        # The stream's tasks in order; past the window when none of it can be taken (its stations all busy), up
        # to ten times as far, so that busy stations do not hold up the others' tasks.
        if self.config.traffic and not any(self._takeable(station, here) for _, station in list(self.queue)[:window]):
            self._refill(10 * window)
        for task in list(self.queue):
            task_id, station = task
            node = self.map.stations[station][0]
            if here is not None and here[0] == node:
                continue  # not a task for the truck already there
            if self.config.traffic and not self._takeable(station, here):
                continue  # another's destination, or a truck stands there: a task for later
            if self.config.traffic:
                answer = self.traffic.request(truck.name, Destination(node, goal=task_id), now)
                if not answer.accepted:
                    continue
            elif not self._ghost_route(truck, node, task_id, i):
                continue
            self.queue.remove(task)
            n = self.map.nodes[node]
            heading = n.theta if n.theta is not None else 0.0
            truck.task, truck.started, truck.inside_since, truck.node = task_id, now, None, node
            truck.goal = Goal2D(n.x, n.y, heading, self.config.tolerance)
            truck.run = truck.run if not self.config.traffic else RouteRun()
            return
        if self.config.traffic and now - truck.idle_since >= PARK_AFTER and here is not None:
            self._park(truck, here[0], now)

    def _scripted(self, truck: _Truck, now: float) -> None:
        if not truck.script:
            return
        target = truck.script[0]
        node = self.map.stations[target][0] if target in self.map.stations else target
        if not self.traffic.request(truck.name, Destination(node, goal=f"{truck.name}-{target}"), now).accepted:
            return
        truck.script.pop(0)
        n = self.map.nodes[node]
        truck.task, truck.started, truck.inside_since, truck.node = f"{truck.name}-{target}", now, None, node
        truck.goal = Goal2D(n.x, n.y, n.theta or 0.0, self.config.tolerance)
        truck.run = RouteRun()

    def _park(self, truck: _Truck, here: str, now: float) -> None:
        """A truck with nothing it may do goes to a free parking place (as a fleet manager sends it), so that it
        stands on no station another task needs."""
        if here in self.map.parking:
            return
        place = self.traffic.free_parking(truck.name)
        if (
            place is None
            or not self.traffic.request(truck.name, Destination(place, goal=f"park-{truck.name}"), now).accepted
        ):
            return
        node = self.map.nodes[place]
        truck.task, truck.started, truck.inside_since, truck.node = f"move-{truck.name}", now, None, place
        truck.goal = Goal2D(node.x, node.y, node.theta or 0.0, self.config.tolerance)
        truck.run = RouteRun()

    def _takeable(self, station: str, here: tuple[str, float] | None) -> bool:
        node = self.map.stations[station][0]
        return (here is None or here[0] != node) and self.traffic.reserved_by(node, self.map.vehicle_type) is None

    def _ghost_route(self, truck: _Truck, node: str, task_id: str, i: int) -> bool:
        located = self.traffic.locate(truck.name)
        if located is None:
            return False
        try:
            route = self.router.route(located[0], located[1], node)
        except NoRoute:
            return False
        plan = make_plan(self.table, self.map, truck.name, task_id, task_id, route)
        run = RouteRun()
        message = grant_message(truck.name, plan, plan.last, "", self.motion, 0)
        run.grant(plan.revision, path_of(message), plan.last)
        truck.run = run
        return True

    # -- the loop ----------------------------------------------------------------------------------------------------
    def run(self) -> FloorResult:
        cfg = self.config
        started = time.perf_counter()
        steps = round(cfg.duration / cfg.control_period)
        substeps = round(cfg.control_period / cfg.plant_step)
        n = cfg.trucks
        v_cmd, d_cmd = np.zeros(n), np.zeros(n)
        for k in range(steps):
            now = k * cfg.control_period
            noise = self.rng.normal(size=(n, 3)) * np.array([cfg.position_noise, cfg.position_noise, cfg.heading_noise])
            measured = self.pose + noise
            if cfg.traffic:
                self._traffic(measured, now)
            else:
                for i, t in enumerate(self.trucks):
                    self.traffic.observe(
                        t.name, float(measured[i, 0]), float(measured[i, 1]), float(measured[i, 2]), now
                    )
            for i, t in enumerate(self.trucks):
                v_cmd[i], d_cmd[i] = self._control(t, i, measured[i], now)
            if cfg.traffic:  # the ghost's bodies pass through each other: nothing to check
                self._bodies(now, v_cmd)
            for i, t in enumerate(self.trucks):
                if t.in_field or now < t.bumper_until or t.incident == "estop":
                    v_cmd[i] = 0.0
            for _ in range(substeps):
                self.motor = motors_step(self.motor, v_cmd, d_cmd, self.limits)
                x, y, th = kinematics_step(
                    self.pose[:, 0],
                    self.pose[:, 1],
                    self.pose[:, 2],
                    self.motor.v,
                    self.motor.delta,
                    cfg.plant_step,
                    cfg.profile.geometry.wheelbase,
                )
                self.pose = np.column_stack([x, y, th])
            self._unmoved(now)
            if cfg.trace and k % max(1, round(cfg.trace / cfg.control_period)) == 0:
                self.result.trace.append((now, self.pose.copy(), np.asarray(self.motor.v).copy()))
        res = self.result
        res.decisions = list(self.traffic.ledger.decisions)
        res.counters = dict(self.traffic.ledger.counters)
        res.wall_time = time.perf_counter() - started
        return res

    def _traffic(self, measured: np.ndarray, now: float) -> None:
        for incident in self.config.incidents:
            if incident.at <= now:
                next(t for t in self.trucks if t.name == incident.truck).incident = incident.kind
        for i, t in enumerate(self.trucks):
            if t.incident == "wifi":
                if now - self.traffic.trucks[t.name].pose_time > POSE_FRESH:
                    self.traffic.freeze(t.name, "offline")
                continue  # the dispatcher no longer hears from it
            self.traffic.observe(t.name, float(measured[i, 0]), float(measured[i, 1]), float(measured[i, 2]), now)
            frozen = "e-stopped" if t.incident == "estop" else "bumper" if now < t.bumper_until else None
            self.traffic.freeze(t.name, frozen)
        tick = self.traffic.tick(now)
        for name in tick.changed:
            self._send_grant(name)
        for name, destination in tick.evictions:
            truck = next(t for t in self.trucks if t.name == name)
            if truck.task is None and self.traffic.request(name, destination, now).accepted:
                node = self.map.nodes[destination.node]
                truck.task, truck.started, truck.node = f"move-{name}", now, destination.node
                truck.goal = Goal2D(node.x, node.y, node.theta or 0.0, self.config.tolerance)
                truck.run = RouteRun()
        for t in self.trucks:
            if t.run is not None and not t.run.revision:
                self._send_grant(t.name)

    def _send_grant(self, name: str) -> None:
        state = self.traffic.trucks[name]
        truck = next(t for t in self.trucks if t.name == name)
        if state.plan is None or truck.run is None or truck.incident == "wifi":
            return
        message = grant_message(name, state.plan, state.granted, "", self.motion, 0)
        refused = truck.run.grant(state.plan.revision, path_of(message), state.granted)
        if refused is not None:
            self.result.counters["grants_refused"] = self.result.counters.get("grants_refused", 0) + 1

    def _control(self, t: _Truck, i: int, measured: np.ndarray, now: float) -> tuple[float, float]:
        if t.dwell_until is not None:
            if now >= t.dwell_until:
                t.dwell_until = None
                if not (t.task or "").startswith("move-"):
                    self.result.tasks += 1
                t.task = t.goal = t.run = None
                t.idle_since = now
            return 0.0, t.held_delta
        if t.task is None:
            self._dispatch(t, i, now)
            if t.task is None:
                return 0.0, t.held_delta
        assert t.run is not None and t.goal is not None
        pose = (float(measured[0]), float(measured[1]), float(measured[2]))
        odometry = (float(np.asarray(self.motor.v)[i]), float(np.asarray(self.motor.delta)[i]))
        sample = route_sample(
            t.run, pose, odometry, t.goal, self.params, self.follow, self.config.control_period, t.held_delta
        )
        t.held_delta = sample.delta
        if sample.command is not None:
            nav = sample.command.nav
            tol_p, tol_h = t.goal.tolerance or self.config.tolerance
            inside = float(nav.rho) <= tol_p and abs(float(nav.theta_e)) <= tol_h
            t.inside_since = (t.inside_since if t.inside_since is not None else now) if inside else None
            if t.inside_since is not None and now - t.inside_since >= SUCCESS_DWELL:
                self.result.task_times.append(now - t.started)
                self.result.arrivals.append((now, t.name, t.node))
                if self.config.traffic:
                    self.traffic.finished(t.name)
                t.dwell_until = now + (self.config.dwell if not (t.task or "").startswith("move-") else 0.0)
                return 0.0, t.held_delta
        return sample.v, sample.delta

    def _bodies(self, now: float, v_cmd: np.ndarray) -> None:
        body_speed = self.motor.v * np.cos(self.motor.delta)
        report = self.bodies.check(self.pose, body_speed)
        res = self.result
        res.least_distance = min(res.least_distance, report.least_distance)
        if not self.config.traffic:
            return
        touching = set()
        for contact in report.contacts:
            touching.add(contact.first)
            if contact.kind == "truck":
                touching.add(contact.second)
        for i, t in enumerate(self.trucks):
            if t.name in touching and now >= t.bumper_until:
                other = next((c.second for c in report.contacts if c.first == t.name), "")
                res.collisions.append((now, t.name, other))
                t.bumper_until = now + BUMPER_HOLD
            was = t.in_field
            t.in_field = report.fields[i] is not None
            if t.in_field and not was:
                res.field_stops += 1

    def _unmoved(self, now: float) -> None:
        for i, t in enumerate(self.trucks):
            x, y = float(self.pose[i, 0]), float(self.pose[i, 1])
            wait = self.traffic.trucks[t.name].wait
            behind_stopped = wait is not None and any(self.traffic.trucks[o].frozen for o in wait.trucks)
            busy = t.task is not None and t.dwell_until is None and not t.incident and not behind_stopped
            if not busy or math.hypot(x - t.moved_from[0], y - t.moved_from[1]) > MOVED:
                t.moved_from, t.moved_at, t.stuck = (x, y), now, False
                continue
            unmoved = now - t.moved_at
            self.result.longest_unmoved = max(self.result.longest_unmoved, unmoved)
            if unmoved > self.config.stuck_after and not t.stuck:
                t.stuck = True
                self.result.deadlocks += 1


def run_floor(config: FloorConfig) -> FloorResult:
    return FloorSim(config).run()
