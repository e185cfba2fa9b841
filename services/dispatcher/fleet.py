"""What the dispatcher knows of the fleet, as pure state: which services of which truck are alive, where each
truck is, what it is doing, its goal queue and mission. No I/O."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from pydantic import ValidationError

from schemas import Goal, Mission, VehicleStatus, now_ns

ONBOARD = ("localisation", "controller", "plc")
TERMINAL = ("succeeded", "aborted", "canceled")
MAX_VEHICLES = 1000
"""Trucks the dispatcher tracks at most (every one it knows of is in a ``FleetStatus``)."""
MAX_QUEUED = 100
"""Goals queued per truck at most."""
MAX_SERVICES = 16


@dataclass
class MissionRun:
    mission: Mission
    step: int = 0
    dwell_until: float | None = None
    """Monotonic time at which the dwell at the current step ends."""
    paused_since: float | None = None
    """Monotonic time its truck went offline: the mission waits for it (nothing is sent, no dwell ends)."""
    reconcile_at: float | None = None
    """Monotonic time after the truck's return at which the dispatcher checks the truck still has the step's
    goal (a controller restarted while offline has lost it: the step is sent again, under the same goal id)."""

    def goal_id(self, step: int | None = None) -> str:
        return f"{self.mission.mission_id}.{self.step if step is None else step}"[:64]

    def goal(self, vehicle: str, stamp: int, max_age: float, step: int | None = None) -> Goal:
        """The goal of one step (the current one by default). Steps and goals share their constraints, so
        this holds for every step of a valid mission; ``ValueError`` says which step if it ever does not."""
        index = self.step if step is None else step
        s = self.mission.steps[index]
        try:
            return Goal(
                stamp=stamp,
                goal_id=self.goal_id(index),
                vehicle=vehicle,
                x=s.x,
                y=s.y,
                theta=s.theta,
                tolerance_position=s.tolerance_position,
                tolerance_heading=s.tolerance_heading,
                max_age=max_age,
            )
        except ValidationError as error:
            raise ValueError(f"step {index} is not a valid goal: {error.errors()[0]['msg']}") from error


@dataclass
class VehicleInfo:
    vehicle: str
    services: set[str] = field(default_factory=set)
    pose: tuple[float, float, float] | None = None
    pose_time: float = -math.inf
    pose_stamp: int | None = None
    """The last pose's own stamp (the truck's clock): how old the fleet's view is, behind a slow link."""
    mode: str = ""
    state_goal_id: str | None = None
    """The goal the controller's last state names (``None``: it has none)."""
    state_time: float = -math.inf
    offline_at: float = -math.inf
    back_at: float = -math.inf
    """Monotonic times (the dispatcher's clock) the truck last went offline and came back."""
    revoke: str | None = None
    """A goal of this truck's that went to another while it was offline: canceled when it is back, if it still
    has it (no goal driven twice)."""
    goal_id: str | None = None
    goal_state: str | None = None
    goal_pose: tuple[float, float, float] | None = None
    """Where its goal is (the last one it accepted, until it ends)."""
    traffic: str = ""
    """What traffic control says of it (``waiting for forklift-2 at N7``), set by the dispatcher for status."""
    error_position: float | None = None
    error_heading: float | None = None
    last_fault: str = ""
    estop_holds: list[str] = field(default_factory=list)
    plc_faults: tuple[str, ...] = ()
    """What the plc's latest feedback says is wrong (a drive or steer fault, a tripped watchdog)."""
    queue: deque[Goal] = field(default_factory=deque)
    sending: bool = False
    """A goal from the queue is on its way to the truck (the next is sent once it is answered)."""
    mission: MissionRun | None = None
    since: int | None = None
    """When the truck last came online or went offline (the dispatcher's wall clock, ns)."""
    offline_reason: str = ""

    @property
    def online(self) -> bool:
        return all(s in self.services for s in ONBOARD)

    @property
    def idle(self) -> bool:
        busy = self.goal_state in ("accepted", "active") or bool(self.queue) or self.mission is not None
        return self.online and not busy

    def status(self, now: float) -> VehicleStatus:
        return VehicleStatus(
            vehicle=self.vehicle,
            services=sorted(self.services),
            pose=list(self.pose) if self.pose else None,
            pose_age=None if self.pose is None else max(0.0, now - self.pose_time),
            pose_stamp=self.pose_stamp,
            mode=self.mode,
            goal_id=self.goal_id,
            goal_state=self.goal_state,
            error_position=self.error_position,
            error_heading=self.error_heading,
            last_fault=self.last_fault,
            estop_holds=self.estop_holds,
            queued=len(self.queue),
            mission_id=self.mission.mission.mission_id if self.mission else None,
            idle=self.idle,
            online=self.online,
            since=self.since,
            offline_reason="" if self.online else self.offline_reason,
            traffic=self.traffic,
        )


@dataclass
class FleetState:
    vehicles: dict[str, VehicleInfo] = field(default_factory=dict)

    def get(self, vehicle: str) -> VehicleInfo:
        """A vehicle the dispatcher knows (``KeyError`` for one it does not: only liveliness adds vehicles)."""
        return self.vehicles[vehicle]

    def known(self, vehicle: str) -> VehicleInfo | None:
        return self.vehicles.get(vehicle)

    def on_alive(self, vehicle: str, service: str, alive: bool) -> bool | None:
        """Record a liveliness change; True when the vehicle just went offline, None when it was refused (one
        vehicle or service more than the bounds)."""
        info = self.vehicles.get(vehicle)
        if info is None:
            if not alive or len(self.vehicles) >= MAX_VEHICLES:
                return None if alive else False
            info = self.vehicles[vehicle] = VehicleInfo(vehicle)
        if alive and service not in info.services and len(info.services) >= MAX_SERVICES:
            return None
        was = info.online
        (info.services.add if alive else info.services.discard)(service)
        if was != info.online:
            info.since = now_ns()
            info.offline_reason = "" if info.online else f"{service} lost"
        return was and not info.online

    def nearest_idle(self, x: float, y: float, exclude: set[str] | None = None) -> str | None:
        best, best_distance = None, math.inf
        for info in self.vehicles.values():
            if not info.idle or info.pose is None or info.vehicle in (exclude or set()):
                continue
            distance = math.hypot(info.pose[0] - x, info.pose[1] - y)
            if distance < best_distance:
                best, best_distance = info.vehicle, distance
        return best
