"""A controller's configuration (the gains, options, limits and policies it runs with) and the goal validation
that follows from it."""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from schemas import Goal
from schemas.vehicle import PAPER_TRUCK, VehicleProfile
from services.common.limits import DriveLimits
from services.common.profile import drive_limits
from services.controller.fleet_link import CommsLossPolicy
from services.controller.modes import ControllerKind
from services.controller.params import GAIN_SETS, Gains, Options, RobustOptions, gain_set
from services.controller.progress import ProgressPolicy


@dataclass(frozen=True)
class ControllerConfig:
    vehicle: str
    controller: ControllerKind = ControllerKind.ROBUST
    """The controller a goal gets unless it names one: ``robust`` arrives from anywhere; the paper's ``hybrid``
    and ``global`` are one setting away."""
    gains: Gains = field(default_factory=lambda: gain_set("paper-experiment"))
    options: Options = field(default_factory=Options)
    robust: RobustOptions = field(default_factory=RobustOptions)
    profile: VehicleProfile = PAPER_TRUCK
    """The truck: its wheelbase is the law's l, its limits and workspace the defaults of the two below."""
    workspace: tuple[float, float, float, float] | None = None
    """x_min, x_max, y_min, y_max of reachable goals, m (poses are plausible within it plus a margin); ``None``:
    the profile's. A site may narrow it."""
    limits: DriveLimits | None = None
    """Every command is clamped to these (as the plc clamps again); ``None``: the profile's. A site may lower
    them, never raise them above the profile's."""
    min_tolerance_position: float = 0.01
    """The NAV200 sees 8 mm: a goal asking for less cannot be confirmed."""
    min_tolerance_heading: float = 0.003
    pose_timeout: float = 0.25
    """s without a valid pose after which the command is zero."""
    abort_after: float = 2.0
    """A goal is aborted when no valid pose has arrived for this long, or the plc has been silent or faulted."""
    success_dwell: float = 1.0
    goal_timeout: float = 300.0
    control_period: float = 0.1
    controllers: tuple[ControllerKind, ...] = tuple(ControllerKind)
    """Controllers a goal may ask for."""
    progress: ProgressPolicy = field(default_factory=ProgressPolicy)
    """When a goal that makes no progress is aborted."""
    comms_loss: CommsLossPolicy = field(default_factory=CommsLossPolicy)
    """What the truck does when the fleet heartbeat stops (default: hold after 1 s)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "controller", _kind(self.controller))
        object.__setattr__(self, "controllers", tuple(_kind(name) for name in self.controllers))
        object.__setattr__(self, "gains", replace(self.gains, l=self.profile.geometry.wheelbase))
        truck = drive_limits(self.profile)
        limits = self.limits or truck
        if limits.v_max > truck.v_max or limits.delta_max > truck.delta_max:
            raise ValueError(
                f"limits (v_max {limits.v_max:g}, delta_max {limits.delta_max:g}) exceed the profile "
                f"{self.profile.name!r} (v_max {truck.v_max:g}, delta_max {truck.delta_max:g})"
            )
        object.__setattr__(self, "limits", limits)
        if self.workspace is None:
            object.__setattr__(self, "workspace", self.profile.workspace.bounds())

    @property
    def drive_limits(self) -> DriveLimits:
        assert self.limits is not None  # set in __post_init__
        return self.limits

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        assert self.workspace is not None  # set in __post_init__
        return self.workspace

    @classmethod
    def from_file(cls, path: Path, vehicle: str, profile: VehicleProfile = PAPER_TRUCK) -> ControllerConfig:
        """A JSON config: ``{"controller", "gains": NAME | {...}, "options": {...}, "workspace": [...], ...}``."""
        data: dict[str, Any] = json.loads(path.read_text())
        return cls.from_dict(data, vehicle, profile)

    @classmethod
    def from_dict(cls, data: dict[str, Any], vehicle: str, profile: VehicleProfile = PAPER_TRUCK) -> ControllerConfig:
        data = dict(data)
        known = set(cls.__dataclass_fields__) - {"vehicle", "profile"}
        if unknown := set(data) - known:
            raise ValueError(f"unknown controller settings: {sorted(unknown)}")
        gains = data.pop("gains", "paper-experiment")
        if isinstance(gains, str):
            gains = gain_set(gains)
        elif isinstance(gains, dict):
            base = gain_set(gains.pop("set", "paper-experiment"))
            gains = replace(base, **gains)
        else:
            raise ValueError(f"gains must be a set name ({', '.join(GAIN_SETS)}) or an object")
        if "limits" in data:
            truck = drive_limits(profile)
            data["limits"] = DriveLimits(**{"v_max": truck.v_max, "delta_max": truck.delta_max, **data["limits"]})
        options = Options(**data.pop("options", {}))
        if "progress" in data:
            data["progress"] = ProgressPolicy(**data["progress"])
        if "comms_loss" in data:
            data["comms_loss"] = CommsLossPolicy(**data["comms_loss"])
        robust = RobustOptions(**data.pop("robust", {}))
        if "workspace" in data:
            data["workspace"] = tuple(float(v) for v in data["workspace"])
            if len(data["workspace"]) != 4:
                raise ValueError("workspace must be [x_min, x_max, y_min, y_max]")
        if "controllers" in data:
            data["controllers"] = tuple(data["controllers"])
        config = cls(vehicle=vehicle, gains=gains, options=options, robust=robust, profile=profile, **data)
        if config.controller not in config.controllers:
            allowed = ", ".join(kind.value for kind in config.controllers)
            raise ValueError(f"controller {config.controller.value!r} is not among the allowed ({allowed})")
        return config


def validate_goal(goal: Goal, config: ControllerConfig, busy_ids: set[str]) -> str | None:
    """The reason a goal is refused, or ``None``."""
    if goal.vehicle not in (config.vehicle, "any"):
        return f"unknown vehicle {goal.vehicle!r}: this controller drives {config.vehicle!r}"
    x_min, x_max, y_min, y_max = config.bounds
    if not (x_min <= goal.x <= x_max and y_min <= goal.y <= y_max):
        return f"goal ({goal.x:g}, {goal.y:g}) is outside the workspace x {x_min:g}…{x_max:g}, y {y_min:g}…{y_max:g}"
    if goal.tolerance_position < config.min_tolerance_position:
        return (
            f"position tolerance {goal.tolerance_position:g} m is tighter than the sensor can see "
            f"(at least {config.min_tolerance_position:g} m)"
        )
    if goal.tolerance_heading < config.min_tolerance_heading:
        return (
            f"heading tolerance {goal.tolerance_heading:g} rad is tighter than the sensor can see "
            f"(at least {config.min_tolerance_heading:g} rad)"
        )
    if goal.controller is not None and goal.controller not in config.controllers:
        allowed = ", ".join(kind.value for kind in config.controllers)
        return f"controller {goal.controller.value!r} is not available (allowed: {allowed})"
    if goal.goal_id in busy_ids:
        return f"goal id {goal.goal_id!r} is already in use"
    return None


def _kind(name: ControllerKind | str) -> ControllerKind:
    try:
        return ControllerKind(name)
    except ValueError:
        known = ", ".join(kind.value for kind in ControllerKind)
        raise ValueError(f"unknown controller {name!r}; known: {known}") from None
