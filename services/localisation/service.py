"""The localisation service: polls the NAV200 at a fixed rate and publishes valid poses as ``Pose2D``.

It never publishes a pose that the validity rules refuse; every poll's outcome is counted in ``Health``; a lost
port is reopened with backoff and the start-up sequence re-run; so is a sensor that stops answering or falls out
of positioning mode.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from schemas import ActuatorFeedback, Message, Pose2D, now_ns
from schemas.keys import FEEDBACK, POSE
from schemas.vehicle import PAPER_TRUCK, VehicleProfile
from services.common.runtime import ServiceRuntime
from services.common.timer import LoopTimer
from services.localisation.nav200.codec import Nav200Error
from services.localisation.nav200.driver import (
    DriverConfig,
    Nav200Driver,
    Nav200PortError,
    Nav200Resyncing,
    PoseResult,
    SerialSettings,
)

log = logging.getLogger(__name__)
RESTART_AFTER_TIMEOUTS = 5
FEEDBACK_MAX_AGE = 0.5


@dataclass
class LocalisationConfig:
    vehicle: str
    serial: SerialSettings
    driver: DriverConfig = field(default_factory=DriverConfig)
    rate: float = 10.0
    speed_input: bool = False
    profile: VehicleProfile = PAPER_TRUCK
    """The truck: its wheelbase for the speed input, and where the NAV200 sits on it."""
    backoff_initial: float = 0.1
    backoff_max: float = 0.5

    def __post_init__(self) -> None:
        if not 0.1 <= self.rate <= 50.0:
            raise ValueError(f"rate must be within 0.1–50 Hz, got {self.rate}")


@dataclass
class SpeedInput:
    """The latest measured drive speed and steering angle from ``feedback``."""

    clock: Callable[[], float] = time.monotonic
    v: float = 0.0
    delta: float = 0.0
    received: float = -math.inf
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def update(self, message: Message, key: str) -> None:
        assert isinstance(message, ActuatorFeedback)
        with self._lock:
            self.v, self.delta, self.received = message.v, message.delta, self.clock()

    def map_frame(self, theta: float, profile: VehicleProfile) -> tuple[float, float, float] | None:
        """The sensor's (vx, vy, ω) in the map frame from kinematics (1)–(3) at the reference point (heading
        ``theta``) and the NAV200's mount on the truck, or ``None`` when the feedback is stale."""
        with self._lock:
            if self.clock() - self.received > FEEDBACK_MAX_AGE:
                return None
            v, delta = self.v, self.delta
        forward = v * math.cos(delta)
        omega = -v * math.sin(delta) / profile.geometry.wheelbase
        mount = profile.nav200
        c, s = math.cos(theta), math.sin(theta)
        offset_x, offset_y = c * mount.x - s * mount.y, s * mount.x + c * mount.y  # sensor − reference, map frame
        return forward * c - omega * offset_y, forward * s + omega * offset_x, omega


class LocalisationService:
    def __init__(
        self, config: LocalisationConfig, runtime: ServiceRuntime, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.config = config
        self.runtime = runtime
        self.clock = clock
        self.driver = Nav200Driver(config.serial, config.driver, clock=clock)
        self.speed = SpeedInput(clock=clock)
        self.started = False
        self.last_theta: float | None = None
        self._consecutive_timeouts = 0
        self._backoff = config.backoff_initial
        self._next_attempt = -math.inf

    def run(self) -> None:
        if self.config.speed_input:
            self.runtime.subscribe(FEEDBACK, self.speed.update)
        timer = LoopTimer(1.0 / self.config.rate, clock=self.clock)
        timer.start()
        try:
            while not self.runtime.stop_event.is_set():
                self.cycle(timer.deadline)
                timer.wait()
                self.runtime.health.overruns = timer.overruns
        finally:
            self.driver.close()

    def cycle(self, deadline: float) -> PoseResult | None:
        """One period: make sure the sensor is up, poll once, publish a valid pose."""
        health = self.runtime.health
        if not self._ensure_started(deadline):
            return None
        speed = None
        if self.config.speed_input and self.last_theta is not None:
            speed = self.speed.map_frame(self.last_theta, self.config.profile)
        before = (self.driver.decoder.stats.bad_bcc, self.driver.decoder.stats.bad_header)
        try:
            result = self.driver.poll(speed, deadline)
        except Nav200PortError as error:
            self._lost(error)
            return None
        stats = self.driver.decoder.stats
        framing = stats.bad_bcc - before[0] + stats.bad_header - before[1]
        if framing:
            health.count("framing_errors", framing)
        health.count("polls")
        age = self.driver.reply_age()
        if result.valid and age > self.driver.config.reply_timeout:
            # Held up between the reply and here: as stale as a late reply, and dropped the same way.
            result = PoseResult(None, "late", f"pose {age * 1e3:.0f} ms old at publishing")
        if result.valid and result.position is not None:
            self._consecutive_timeouts = 0
            p = result.position
            x, y, theta = self.config.profile.nav200.to_reference(p.x, p.y, p.theta)
            self.last_theta = theta
            pose = Pose2D(
                stamp=now_ns(), x=x, y=y, theta=theta, quality=p.quality, reflectors=p.reflectors, source="nav200"
            )
            self.runtime.publish(POSE, pose)
            health.count("valid_poses")
            return result
        health.count(f"invalid:{result.reason}")
        if result.reason == "timeout":
            self._consecutive_timeouts += 1
            if self._consecutive_timeouts >= RESTART_AFTER_TIMEOUTS:
                log.warning(
                    "%s: %d polls unanswered, re-running the start-up sequence",
                    self.config.vehicle,
                    self._consecutive_timeouts,
                )
                self.started = False
                self._consecutive_timeouts = 0
        elif result.reason == "error_reply" and "wrong command" in result.detail:
            self.started = False  # the sensor left positioning mode (reset, or someone else's command)
        return result

    def _ensure_started(self, deadline: float) -> bool:
        health = self.runtime.health
        if self.started:
            return True
        if self.clock() < self._next_attempt:
            return False
        try:
            if not self.driver.is_open:
                self.driver.open()
                health.count("port_opens")
                if health.counters["port_opens"] > 1:
                    health.count("reconnects")
            self.driver.start(deadline=deadline + 1.0)
        except Nav200PortError as error:
            self._lost(error)
            return False
        except Nav200Resyncing:
            health.count("invalid:resync")  # late replies still draining after a timeout: try next period
            return False
        except Nav200Error as error:
            health.count("start_failures")
            log.warning("%s: NAV200 start-up failed: %s", self.config.vehicle, error)
            self._schedule_retry()
            return False
        self.started = True
        self._backoff = self.config.backoff_initial
        log.info("%s: NAV200 on %s in positioning mode", self.config.vehicle, self.config.serial.url)
        return True

    def _lost(self, error: Exception) -> None:
        log.warning("%s: %s; reopening with backoff", self.config.vehicle, error)
        self.runtime.health.count("port_errors")
        self.driver.close()
        self.started = False
        self._schedule_retry()

    def _schedule_retry(self) -> None:
        self._next_attempt = self.clock() + self._backoff
        self._backoff = min(self.config.backoff_max, self._backoff * 2.0)
