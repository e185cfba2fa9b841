"""A vehicle profile: one validated description of a truck model, read by every process that needs to know the
truck (controller, plc, localisation, simulator, replay, analysis). ``docs/profile.md`` describes the file.

The default, ``PAPER_TRUCK``, is the truck of the paper's experiment.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Geometry(_Section):
    """The truck seen from above, in its own frame: x forwards, y to the left, origin at the reference point."""

    reference: Literal["front_axle_centre"] = "front_axle_centre"
    """The point a pose describes: the middle of the front (load) axle, where the paper's kinematics put it."""
    wheelbase: Positive = 1.2
    """l: the rear drive-and-steer wheel to the front axle, m."""
    rear_overhang: NonNegative = 0.45
    """Body behind the rear wheel, m."""
    front_overhang: NonNegative = 0.35
    """Body ahead of the front axle, to the fork carriage, m."""
    width: Positive = 1.1
    fork_length: Positive = 1.15
    fork_spread: Positive = 0.6
    """Distance between the forks' centre lines, m."""
    wheel_length: Positive = 0.4
    wheel_width: Positive = 0.16


class SensorMount(_Section):
    """Where the NAV200 sits on the truck, relative to the reference point (m, rad, truck frame)."""

    x: Finite = 0.0
    y: Finite = 0.0
    heading: Finite = Field(default=0.0, ge=-math.pi, le=math.pi)
    """The sensor's zero direction relative to the truck's x axis."""

    def to_reference(self, x: float, y: float, theta: float) -> tuple[float, float, float]:
        """The reference point's pose from the sensor's pose (map frame)."""
        body = theta - self.heading
        c, s = math.cos(body), math.sin(body)
        return x - (c * self.x - s * self.y), y - (s * self.x + c * self.y), math.remainder(body, math.tau)

    def to_sensor(self, x: float, y: float, theta: float) -> tuple[float, float, float]:
        """The sensor's pose from the reference point's pose (map frame)."""
        c, s = math.cos(theta), math.sin(theta)
        return x + c * self.x - s * self.y, y + s * self.x + c * self.y, math.remainder(theta + self.heading, math.tau)


class Drive(_Section):
    """The drive wheel: what the truck may be commanded, and what its motor does."""

    v_max: Positive = 1.0
    """Commanded speed limit either way, m/s: the controller and the plc clamp to it, the PLC enforces it."""
    top_speed: Positive = 1.5
    """What the drive motor can physically reach, m/s (the simulator's saturation)."""
    accel: Positive = 0.5
    """m/s²."""
    braking: Positive = 1.0
    """Service braking, m/s²."""
    deadband: NonNegative = 0.005
    """Setpoints below this do not move the truck, m/s."""


class Steering(_Section):
    delta_max: Annotated[float, Field(gt=0.0, lt=math.pi / 2)] = 1.48
    """The steering stop either side, rad."""
    rate: Positive = 1.2
    """rad/s."""
    accel: Positive = 6.0
    """rad/s²."""


class Workspace(_Section):
    """Where goals may lie (poses are plausible within it plus a margin), m."""

    x_min: Finite = -100.0
    x_max: Finite = 100.0
    y_min: Finite = -100.0
    y_max: Finite = 100.0

    @model_validator(mode="after")
    def _ordered(self) -> Workspace:
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise ValueError("the workspace needs x_min < x_max and y_min < y_max")
        return self

    def bounds(self) -> tuple[float, float, float, float]:
        return self.x_min, self.x_max, self.y_min, self.y_max


class VehicleProfile(_Section):
    """One truck model."""

    name: Annotated[str, Field(pattern=r"^[a-z0-9][a-z0-9_.-]{0,62}$")] = "paper-truck"
    description: Annotated[str, Field(max_length=500)] = (
        "The truck of the paper's experiment: one rear drive-and-steer wheel, l = 1.2 m, |v| ≤ 1 m/s, "
        "|δ| ≤ 1.48 rad, a NAV200 over the reference point."
    )
    geometry: Geometry = Field(default_factory=Geometry)
    nav200: SensorMount = Field(default_factory=SensorMount)
    drive: Drive = Field(default_factory=Drive)
    steering: Steering = Field(default_factory=Steering)
    workspace: Workspace = Field(default_factory=Workspace)
    register_map: dict[str, Any] | None = None
    """The PLC's register map (the plc's map format); ``None``: the default map."""

    @model_validator(mode="after")
    def _consistent(self) -> VehicleProfile:
        if self.drive.v_max > self.drive.top_speed:
            raise ValueError(
                f"drive.v_max {self.drive.v_max:g} m/s is above drive.top_speed {self.drive.top_speed:g} m/s"
            )
        return self


PAPER_TRUCK = VehicleProfile()
"""The default profile: the paper's truck."""
