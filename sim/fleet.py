"""The online simulator: N trucks in real time, each with a NAV200 emulator and a PLC emulator on TCP ports
(as serial device servers), the plant driven by the PLC's motors, ground truth published on ``truth``.

One thread steps every truck every 10 ms (PLC cycle, motors, kinematics); one asyncio loop serves every PLC.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from schemas.vehicle import PAPER_TRUCK, VehicleProfile
from services.common.numeric import wrap_angle
from services.common.profile import BUILT_IN, load_profile
from services.common.timer import LoopTimer
from services.plc.registers import map_for
from sim.disturbances import InputDisturbance
from sim.motors import MotorLimits
from sim.nav200.config import EmulatorConfig
from sim.nav200.emulator import Nav200Emulator
from sim.nav200.session import Nav200Session
from sim.plant import kinematics_step
from sim.plc.model import PlcConfig, PlcModel
from sim.plc.server import EventLoopThread, PlcServer
from sim.serial_link import TcpLink

log = logging.getLogger(__name__)
PLANT_STEP = 0.01
DEFAULT_STARTS = ((-5.47, 2.19, -1.414), (0.0, 6.0, 0.0))


def default_start(index: int) -> tuple[float, float, float]:
    """Truck 1 at the paper's experiment start, truck 2 facing away from its demo goal, then a column."""
    if index < len(DEFAULT_STARTS):
        return DEFAULT_STARTS[index]
    return (-8.0, -6.0 + 3.0 * (index - len(DEFAULT_STARTS)), 0.0)


@dataclass
class VehicleSpec:
    vehicle: str
    start: tuple[float, float, float]
    nav200: EmulatorConfig = field(default_factory=EmulatorConfig)
    disturbance: InputDisturbance = field(default_factory=InputDisturbance)
    watchdog: float = 0.25
    profile: VehicleProfile = PAPER_TRUCK
    """The truck model: wheelbase, motors, where the NAV200 sits, the PLC's register map."""
    line_rate: int | None = 19200
    latching: bool = True
    """False: the PLC clears its faults by itself and needs no enable edge (``sim.plc.model``)."""


@dataclass
class FleetScenario:
    vehicles: list[VehicleSpec]
    host: str = "127.0.0.1"
    base_port: int = 4000
    seed: int = 0

    @classmethod
    def default(cls, names: list[str], host: str = "127.0.0.1", base_port: int = 4000) -> FleetScenario:
        return cls(
            [VehicleSpec(name, default_start(i), nav200=EmulatorConfig(seed=i)) for i, name in enumerate(names)],
            host=host,
            base_port=base_port,
        )

    @classmethod
    def from_file(cls, path: Path) -> FleetScenario:
        """``{"vehicles": [{"vehicle", "start": [x, y, θ], "profile", "nav200": {...}, "disturbance": {...}}], ...}``
        (``profile``: a built-in name or a file, relative to the scenario's folder)."""
        data: dict[str, Any] = json.loads(path.read_text())
        specs = []
        for i, row in enumerate(data.pop("vehicles")):
            start = tuple(float(v) for v in row.get("start", default_start(i)))
            if len(start) != 3 or not all(math.isfinite(v) for v in start):
                raise ValueError(f"vehicle {i}: start must be [x, y, theta]")
            specs.append(
                VehicleSpec(
                    row["vehicle"],
                    start,
                    nav200=EmulatorConfig(**row.get("nav200", {"seed": i})),
                    disturbance=InputDisturbance(**row.get("disturbance", {})),
                    watchdog=float(row.get("watchdog", 0.25)),
                    profile=_profile(row.get("profile"), path.parent),
                    line_rate=row.get("line_rate", 19200),
                    latching=bool(row.get("latching", True)),
                )
            )
        return cls(specs, **data)


class SimVehicle:
    def __init__(
        self,
        spec: VehicleSpec,
        nav_port: int,
        plc_port: int,
        host: str,
        loop: EventLoopThread,
        rng: np.random.Generator,
    ) -> None:
        self.spec = spec
        self.x, self.y, self.theta = spec.start
        self.wheelbase = spec.profile.geometry.wheelbase
        self.rng = rng
        self.lock = threading.Lock()
        self.plc = PlcModel(
            PlcConfig(
                register_map=map_for(spec.profile),
                watchdog_timeout=spec.watchdog,
                motors=MotorLimits.for_profile(spec.profile, PLANT_STEP),
                latching=spec.latching,
            )
        )
        self.sensor_offset = (0.0, 0.0, 0.0)
        """Added to what the NAV200 sees (a sensor that jumps: a fault to inject); the plant is not moved."""
        self.nav200 = Nav200Emulator(spec.nav200, pose_source=self.sensed_pose)
        self.nav_link = TcpLink(lambda: Nav200Session(self.nav200, line_rate=spec.line_rate), host, nav_port)
        self.plc_server = PlcServer(self.plc, listen=(host, plc_port), loop=loop, run_cycle=False)
        self.disturbance = (0.0, 0.0, 0.0)
        self._steps = 0

    def pose(self) -> tuple[float, float, float]:
        with self.lock:
            return self.x, self.y, self.theta

    def sensed_pose(self) -> tuple[float, float, float]:
        """What the NAV200 sees: the sensor's pose on the truck (its mount), plus any injected offset."""
        x, y, theta = self.spec.profile.nav200.to_sensor(*self.pose())
        dx, dy, dtheta = self.sensor_offset
        return x + dx, y + dy, float(wrap_angle(theta + dtheta))

    def place(self, x: float, y: float, theta: float) -> None:
        """Put the truck somewhere else (a test or a bench moving it between runs, as by hand)."""
        with self.lock:
            self.x, self.y, self.theta = x, y, theta

    def start(self) -> None:
        self.nav_link.start()
        self.plc_server.start()

    def stop(self) -> None:
        self.nav_link.stop()
        self.plc_server.stop()

    def step(self) -> None:
        """One 10 ms PLC cycle and plant step; disturbances are redrawn every 100 ms."""
        self.plc.step()
        if self._steps % 10 == 0:
            self.disturbance = self._draw()
        self._steps += 1
        eps_v, eps_delta, slip = self.disturbance
        v, delta = self.plc.applied
        if v == 0.0:  # standing: the pose cannot change (no speed, so no disturbance on it either)
            return
        with self.lock:
            self.x, self.y, self.theta = (
                float(value)
                for value in kinematics_step(
                    self.x,
                    self.y,
                    self.theta,
                    v * (1.0 - slip) + eps_v,
                    delta + eps_delta,
                    PLANT_STEP,
                    self.wheelbase,
                )
            )
            self.theta = float(wrap_angle(self.theta))

    def _draw(self) -> tuple[float, float, float]:
        d = self.spec.disturbance
        if d.kind == "uniform":
            return (self.rng.uniform(-d.speed, d.speed), self.rng.uniform(-d.steer, d.steer), 0.0)
        if d.kind == "constant":
            return (d.speed, d.steer, 0.0)
        if d.kind == "slip":
            return (0.0, self.rng.uniform(-d.steer, d.steer), self.rng.uniform(0.0, d.slip))
        return (0.0, 0.0, 0.0)

    @property
    def ports(self) -> dict[str, str]:
        return {"nav200": self.nav_link.url, "plc": self.plc_server.url}


class SimFleet:
    def __init__(self, scenario: FleetScenario, probe: Callable[[SimVehicle, float], None] | None = None) -> None:
        self.scenario = scenario
        self.probe = probe
        """Called after every 10 ms step of every truck, with the step's monotonic time (a bench watching the
        PLC's setpoint and the plant)."""
        self.loop = EventLoopThread()
        rng = np.random.default_rng(scenario.seed)
        self.vehicles = [
            SimVehicle(
                spec,
                scenario.base_port + 2 * i,
                scenario.base_port + 2 * i + 1,
                scenario.host,
                self.loop,
                np.random.default_rng(rng.integers(2**32)),
            )
            for i, spec in enumerate(scenario.vehicles)
        ]
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.overruns = 0

    def start(self) -> SimFleet:
        for vehicle in self.vehicles:
            vehicle.start()
        self._thread = threading.Thread(target=self._run, name="sim-plant", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        timer = LoopTimer(PLANT_STEP)
        timer.start()
        while not self._stop.is_set():
            for vehicle in self.vehicles:
                vehicle.step()
                if self.probe is not None:
                    self.probe(vehicle, time.monotonic())
            timer.wait()
            self.overruns = timer.overruns

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for vehicle in self.vehicles:
            vehicle.stop()
        self.loop.stop()

    def __enter__(self) -> SimFleet:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def ports(self) -> dict[str, dict[str, str]]:
        return {v.spec.vehicle: v.ports for v in self.vehicles}


def _profile(source: str | None, folder: Path) -> VehicleProfile:
    if source is None or source in BUILT_IN:
        return load_profile(source)
    path = Path(source)
    return load_profile(path if path.is_absolute() else folder / path)
