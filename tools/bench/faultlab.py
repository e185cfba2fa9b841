"""A one-truck stack to break on purpose: router, localisation, controller, plc, dispatcher and recorder as their
own processes, and the truck itself (plant, NAV200 and PLC emulators) simulated in this process, so that every
10 ms PLC cycle can be watched and every emulator told to misbehave. ``tools.bench.faults`` runs the faults on
it; ``tests/faults`` runs the same faults as tests.

Every process is started, signalled and restarted as ``forkfleet up`` would; the lab's own Zenoh session sends
goals, forges messages, floods the bus, and keeps a copy of every message it sees (a witness, to count what the
recording lost).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Literal

from schemas import (
    ActuatorFeedback,
    ControllerState,
    DispatchReply,
    DispatchRequest,
    DriveCommand,
    Goal,
    GoalStatus,
    Health,
    MessageRejected,
    decode,
    now_ns,
)
from schemas.keys import DISPATCH_GOAL, DISPATCH_REQUEST
from services.common.zenoh_config import client_config, free_port, free_port_block
from sim.fleet import FleetScenario, SimFleet, SimVehicle, VehicleSpec
from sim.nav200.config import EmulatorConfig
from sim.wire import FaultyWire

VEHICLE = "forklift-1"
START = (-4.0, 0.0, 0.0)
FORGED_MARK = 0.555
"""m/s: the speed of every forged command the faults send (no real command of theirs asks for it)."""
SERVICES = ("localisation", "controller", "plc", "dispatcher", "recorder")


@dataclass(frozen=True)
class Sample:
    """One PLC cycle: the drive setpoint the PLC acts on (zero while disabled or tripped), the wheel's speed and
    the truck's position."""

    t: float
    setpoint: float
    speed: float
    x: float
    y: float


@dataclass
class Witness:
    """Every message the lab's session saw: (monotonic time, key, payload)."""

    seen: deque[tuple[float, str, bytes]] = field(default_factory=lambda: deque(maxlen=2_000_000))

    _lock: threading.Lock = field(default_factory=threading.Lock)

    def on_sample(self, sample: Any) -> None:
        item = (time.monotonic(), str(sample.key_expr), sample.payload.to_bytes())
        with self._lock:
            self.seen.append(item)

    def between(self, start: float, end: float) -> list[tuple[str, bytes]]:
        with self._lock:
            seen = list(self.seen)
        return [(key, payload) for t, key, payload in seen if start <= t <= end]

    def latest(self, key: str, count: int) -> list[bytes]:
        """The last ``count`` payloads seen on ``key``, newest first."""
        with self._lock:
            return [payload for _, k, payload in reversed(self.seen) if k == key][:count]


class FaultLab:
    """``with FaultLab(folder) as lab: ...``: the stack up and driving-ready; everything stopped on exit."""

    def __init__(self, folder: Path, controller: str = "hybrid", latching: bool = True) -> None:
        self.folder = folder
        self.controller = controller
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        base = free_port_block(2)
        self.nav_url, self.plc_url = f"socket://127.0.0.1:{base}", f"socket://127.0.0.1:{base + 1}"
        spec = VehicleSpec(VEHICLE, START, nav200=EmulatorConfig(seed=1), latching=latching)
        self.fleet = SimFleet(FleetScenario([spec], base_port=base), probe=self._probe)
        self.plc_wire = FaultyWire(("127.0.0.1", base + 1))
        """The PLC's serial line as a faulty wire (replies held back, the port gone) between plc and emulator."""
        self.samples: deque[Sample] = deque(maxlen=100_000)
        self._samples_lock = threading.Lock()
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.witness = Witness()
        self.statuses: list[GoalStatus] = []
        self.states: deque[ControllerState] = deque(maxlen=1000)
        self.feedback: ActuatorFeedback | None = None
        self.feedback_at = 0.0
        """When the last feedback arrived (monotonic s)."""
        self.last_cmd: dict[str, Any] = {}
        self.session: Any = None
        self._log: IO[bytes] = (folder / "lab.log").open("ab")
        self._lock = threading.Lock()
        self._subs: list[Any] = []

    # -- the truck ---------------------------------------------------------------------------------------------
    @property
    def truck(self) -> SimVehicle:
        return self.fleet.vehicles[0]

    def _probe(self, vehicle: SimVehicle, t: float) -> None:
        plc = vehicle.plc
        x, y, _ = vehicle.pose()
        sample = Sample(t, float(plc.target_speed), float(plc.motor.v), x, y)
        with self._samples_lock:
            self.samples.append(sample)

    def between(self, start: float, end: float = float("inf")) -> list[Sample]:
        with self._samples_lock:
            samples = list(self.samples)
        return [s for s in samples if start <= s.t <= end]

    def speed(self) -> float:
        return abs(float(self.truck.plc.motor.v))

    # -- processes -----------------------------------------------------------------------------------------------
    def _args(self, name: str) -> list[str]:
        common = ["--connect", self.endpoint, "--log-level", os.environ.get("FORKFLEET_LAB_LOG", "WARNING")]
        config = self.folder / "controller.json"
        if name == "router":
            return ["router", "--listen", self.endpoint]
        if name == "localisation":
            return ["localisation", "--vehicle", VEHICLE, "--port", self.nav_url, "--speed-input", *common]
        if name == "controller":
            return ["controller", "--vehicle", VEHICLE, "--settings", str(config), *common]
        if name == "plc":
            return ["plc", "--vehicle", VEHICLE, "--port", self.plc_url, *common]
        if name == "dispatcher":
            return ["dispatcher", *common]
        return ["record", "--out", str(self.folder / "recordings"), *common]

    def spawn(self, name: str) -> None:
        self.procs[name] = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", *self._args(name)],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    def signal(self, name: str, sig: int) -> None:
        proc = self.procs[name]
        if proc.poll() is None:
            os.killpg(proc.pid, sig)
        if sig in (signal.SIGKILL, signal.SIGTERM):
            proc.wait(10)

    def tokens(self) -> set[str]:
        expected = {f"fleet/{VEHICLE}/alive/{s}" for s in ("localisation", "controller", "plc")}
        return expected | {f"fleet/_/alive/{s}" for s in ("dispatcher", "recorder")}

    def alive(self) -> set[str]:
        try:
            return {str(r.ok.key_expr) for r in self.session.liveliness().get("fleet/*/alive/*", timeout=0.5) if r.ok}
        except Exception:  # the router is down: nothing is known to be alive
            return set()

    def wait_up(self, timeout: float = 30.0) -> float:
        """Seconds until every service's token is visible (``TimeoutError`` after ``timeout``)."""
        began = time.monotonic()
        while time.monotonic() - began < timeout:
            if self.tokens() <= self.alive():
                return time.monotonic() - began
            time.sleep(0.05)
        raise TimeoutError(f"not up after {timeout:g} s: {sorted(self.tokens() - self.alive())}")

    # -- lifecycle -------------------------------------------------------------------------------------------------
    def __enter__(self) -> FaultLab:
        try:
            return self._start()
        except BaseException:
            self.__exit__()  # a lab that did not come up leaves no process behind
            raise

    def _start(self) -> FaultLab:
        import zenoh

        (self.folder / "controller.json").write_text(
            json.dumps({"controller": self.controller, "workspace": [-20, 20, -20, 20]})
        )
        self.fleet.start()
        self.plc_wire.start()
        self.plc_url = self.plc_wire.url
        self.spawn("router")
        end = time.monotonic() + 10
        while True:
            try:
                self.session = zenoh.open(client_config(self.endpoint))
                break
            except zenoh.ZError:
                if time.monotonic() > end:
                    raise
                time.sleep(0.1)
        self._subs = [
            self.session.declare_subscriber("fleet/**", self.witness.on_sample),
            self.session.declare_subscriber(f"fleet/{VEHICLE}/goal/status", self._on_status),
            self.session.declare_subscriber(f"fleet/{VEHICLE}/state", self._on_state),
            self.session.declare_subscriber(f"fleet/{VEHICLE}/feedback", self._on_feedback),
            self.session.declare_subscriber(f"fleet/{VEHICLE}/cmd", self._on_cmd),
        ]
        for name in SERVICES:
            self.spawn(name)
        self.wait_up(60.0)
        return self

    def __exit__(self, *exc: object) -> None:
        for sub in self._subs:
            with contextlib.suppress(Exception):  # the session is already closed
                sub.undeclare()
        for name in (*SERVICES, "router"):
            if name in self.procs and self.procs[name].poll() is None:
                os.killpg(self.procs[name].pid, signal.SIGCONT)
                self.signal(name, signal.SIGTERM)
        if self.session is not None:
            self.session.close()
        self.plc_wire.stop()
        self.fleet.stop()
        self._log.close()

    # -- the bus ---------------------------------------------------------------------------------------------------
    # The lab's own view of the truck: valid messages only (the faults put garbage on these keys on purpose).
    def _on_status(self, sample: Any) -> None:
        with contextlib.suppress(MessageRejected), self._lock:
            self.statuses.append(decode(GoalStatus, sample.payload.to_bytes()))

    def _on_state(self, sample: Any) -> None:
        with contextlib.suppress(MessageRejected):
            self.states.append(decode(ControllerState, sample.payload.to_bytes()))

    def _on_feedback(self, sample: Any) -> None:
        with contextlib.suppress(MessageRejected):
            self.feedback = decode(ActuatorFeedback, sample.payload.to_bytes())
            self.feedback_at = time.monotonic()

    def _on_cmd(self, sample: Any) -> None:
        with contextlib.suppress(MessageRejected):
            command = decode(DriveCommand, sample.payload.to_bytes())
            if command.vehicle == VEHICLE and command.v != FORGED_MARK:
                self.last_cmd = command.model_dump()

    def ask(self, key: str, payload: bytes, timeout: float = 3.0) -> bytes | None:
        for reply in self.session.get(key, payload=payload, timeout=timeout):
            if reply.ok is not None:
                return bytes(reply.ok.payload.to_bytes())
        return None

    def goal(self, goal_id: str, x: float, y: float, theta: float = 0.0) -> DispatchReply:
        goal = Goal(stamp=now_ns(), goal_id=goal_id, vehicle=VEHICLE, x=x, y=y, theta=theta, tolerance_heading=0.05)
        answer = self.ask(DISPATCH_GOAL.key("_"), goal.to_json())
        if answer is None:
            return DispatchReply(stamp=now_ns(), accepted=False, reason="the dispatcher did not answer")
        return decode(DispatchReply, answer)

    def request(
        self, action: Literal["cancel", "estop", "release"], source: str = "operator/lab"
    ) -> DispatchReply | None:
        message = DispatchRequest(stamp=now_ns(), action=action, vehicle=VEHICLE, source=source)
        answer = self.ask(DISPATCH_REQUEST.key("_"), message.to_json())
        return None if answer is None else decode(DispatchReply, answer)

    def final(self, goal_id: str) -> GoalStatus | None:
        with self._lock:
            return next(
                (s for s in self.statuses if s.goal_id == goal_id and s.state in ("succeeded", "aborted", "canceled")),
                None,
            )

    def put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload)

    # -- what went wrong -------------------------------------------------------------------------------------------
    def diagnosis(self, since: float) -> str:
        """What the lab knows about the truck's chain since ``since`` (monotonic s), for a case whose precondition
        failed: how old the plc's last feedback is, its exchange counters, which service processes have exited,
        and the services' last warnings."""
        parts = [f"last plc feedback {time.monotonic() - self.feedback_at:.1f} s ago"]
        health = self.latest_health("plc")
        if health is not None:
            counters = {k: v for k, v in health.counters.items() if not k.startswith("zero:")}
            parts.append(f"plc counters {counters}")
        exited = [f"{name} (exit {proc.returncode})" for name, proc in self.procs.items() if proc.poll() is not None]
        if exited:
            parts.append(f"exited: {', '.join(exited)}")
        self._log.flush()
        began = time.time() - (time.monotonic() - since)
        warnings = [line[24:160] for line in _log_lines(self.folder / "lab.log", began) if " WARNING " in line]
        if warnings:  # the last four different ones
            parts.append("last warnings: " + " | ".join(list(dict.fromkeys(reversed(warnings)))[:4][::-1]))
        return "; ".join(parts)

    def latest_health(self, service: str) -> Health | None:
        """The last valid health message of ``service`` on the truck that the lab's session saw."""
        for payload in self.witness.latest(f"fleet/{VEHICLE}/health/{service}", 5):
            with contextlib.suppress(MessageRejected):
                return decode(Health, payload)
        return None


def _log_lines(path: Path, since: float) -> list[str]:
    """The log's timestamped lines written at or after ``since`` (Unix s)."""
    stamp = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(since))
    with contextlib.suppress(OSError):
        return [line for line in path.read_text(errors="replace").splitlines() if line[:19] >= stamp]
    return []
