"""What the dispatcher knows of the fleet, as pure state: which services of which truck are alive, where each
truck is, what it is doing, its goal queue and mission. No I/O."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from schemas import Goal, Mission, VehicleStatus

ONBOARD = ("localisation", "controller", "plc")
TERMINAL = ("succeeded", "aborted", "canceled")


@dataclass
class MissionRun:
    mission: Mission
    step: int = 0
    dwell_until: float | None = None
    """Monotonic time at which the dwell at the current step ends."""

    def goal_id(self, step: int | None = None) -> str:
        return f"{self.mission.mission_id}.{self.step if step is None else step}"[:64]


@dataclass
class VehicleInfo:
    vehicle: str
    services: set[str] = field(default_factory=set)
    pose: tuple[float, float, float] | None = None
    pose_time: float = -math.inf
    mode: str = ""
    goal_id: str | None = None
    goal_state: str | None = None
    error_position: float | None = None
    error_heading: float | None = None
    last_fault: str = ""
    queue: deque[Goal] = field(default_factory=deque)
    mission: MissionRun | None = None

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
            mode=self.mode[:256],
            goal_id=self.goal_id,
            goal_state=self.goal_state,
            error_position=self.error_position,
            error_heading=self.error_heading,
            last_fault=self.last_fault[:256],
            queued=len(self.queue),
            mission_id=self.mission.mission.mission_id if self.mission else None,
            idle=self.idle,
        )


@dataclass
class FleetState:
    vehicles: dict[str, VehicleInfo] = field(default_factory=dict)

    def get(self, vehicle: str) -> VehicleInfo:
        if vehicle not in self.vehicles:
            self.vehicles[vehicle] = VehicleInfo(vehicle)
        return self.vehicles[vehicle]

    def on_alive(self, vehicle: str, service: str, alive: bool) -> bool:
        """Record a liveliness change; True when the vehicle just went offline."""
        info = self.get(vehicle)
        was = info.online
        (info.services.add if alive else info.services.discard)(service)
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
