"""``forkfleet bench plc``: watchdog stop, a killed service, and one exchange against its wire time.

- Watchdog: a client drives the emulator at 1 m/s and stops writing; time from the last heartbeat change to a
  zero drive setpoint, and the distance rolled from then to standstill against the documented stopping distance
  (watchdog time × speed + v² / 2·braking).
- SIGKILL: the real ``forkfleet plc`` process on a real router drives at 1 m/s and is killed; time from the kill
  to the drive setpoint dropping; a restarted service must not move the truck.
- Exchange: one write-setpoints + read-feedback over a pty paced at 19200 baud, against the wire time of its 50
  bytes (17 + 8 + 8 + 17) at 11 bits each.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from schemas import DriveCommand, now_ns
from services.common.zenoh_config import client_config, free_port
from services.plc.link import PlcLink, PlcLinkConfig
from services.plc.registers import Setpoints
from sim.plc.model import PlcModel
from sim.plc.server import PlcServer
from tools.bench.report import BenchReport, Figure

WIRE_BYTES = 17 + 8 + 8 + 17


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plc-exchanges", type=int, default=100, help="exchanges timed over the pty")


def _wait(predicate: Any, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise RuntimeError(f"timed out waiting for {what}")
        time.sleep(0.002)


def watchdog() -> tuple[float, float, float]:
    model = PlcModel()
    with PlcServer(model, listen=("127.0.0.1", free_port())) as server, PlcLink(PlcLinkConfig(server.url)) as link:
        heartbeat = 0
        link.write(Setpoints(heartbeat=heartbeat))
        end = time.monotonic() + 4.0
        while time.monotonic() < end:
            heartbeat += 1
            link.exchange(Setpoints(enable=True, speed=1.0, heartbeat=heartbeat))
            time.sleep(0.05)
        if model.applied[0] < 0.95:
            raise RuntimeError("the emulator did not reach 1 m/s")
        last_change = model.last_heartbeat_change
        odometer = model.odometer
        _wait(lambda: model.target_speed == 0.0, 2.0, "the watchdog")
        assert model.trip_time is not None
        trip_delay = model.trip_time - last_change
        _wait(lambda: model.applied[0] == 0.0, 5.0, "standstill")
        rolled = model.odometer - odometer
    limits = model.config.motors
    documented = model.config.watchdog_timeout * 1.0 + limits.stopping_distance(1.0)
    return trip_delay, rolled, documented


def sigkill() -> tuple[float, bool]:
    import zenoh

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    model = PlcModel()
    procs: list[subprocess.Popen[bytes]] = []
    log = tempfile.TemporaryFile()  # noqa: SIM115 - shared by the spawned processes, closed in finally

    def spawn(*args: str) -> subprocess.Popen[bytes]:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", *args], stdout=log, stderr=log, start_new_session=True
        )
        procs.append(proc)
        return proc

    try:
        spawn("router", "--listen", endpoint)
        with PlcServer(model, listen=("127.0.0.1", free_port())) as server:
            service = spawn("plc", "--vehicle", "bench-1", "--port", server.url, "--connect", endpoint)
            config = client_config(endpoint)
            _wait(lambda: _connectable(port), 10, "the router")
            with zenoh.open(config) as session:
                seq = [0]

                def send(v: float) -> None:
                    seq[0] += 1
                    cmd = DriveCommand(
                        stamp=now_ns(),
                        vehicle="bench-1",
                        epoch=1,
                        seq=seq[0],
                        v=v,
                        delta=0.0,
                        mode="global",
                        pose_stamp=now_ns(),
                    )
                    session.put("fleet/bench-1/cmd", cmd.to_json())

                end = time.monotonic() + 20.0
                while not model.enabled and time.monotonic() < end:  # fresh commands make the enable edge
                    send(0.0)
                    time.sleep(0.1)
                _wait(lambda: model.enabled, 1.0, "the service enabling the drive")
                end = time.monotonic() + 4.0
                while time.monotonic() < end:
                    send(1.0)
                    time.sleep(0.1)
                os.killpg(service.pid, signal.SIGKILL)
                killed = time.monotonic()
                _wait(lambda: model.target_speed == 0.0, 2.0, "the watchdog after the kill")
                assert model.trip_time is not None
                delay = model.trip_time - killed
                _wait(lambda: model.applied[0] == 0.0, 5.0, "standstill")
                spawn("plc", "--vehicle", "bench-1", "--port", server.url, "--connect", endpoint)
                time.sleep(3.0)  # restarted, no command since: the trip is held, nothing moves
                still = model.applied[0] == 0.0 and not model.enabled and model.watchdog_tripped
                end = time.monotonic() + 3.0
                while time.monotonic() < end and model.applied[0] < 0.2:  # fresh commands resume the drive
                    send(1.0)
                    time.sleep(0.1)
                still = still and model.applied[0] >= 0.2
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait(10)
        log.close()
    return delay, still


def _connectable(port: int) -> bool:
    import socket

    with socket.socket() as sock:
        return sock.connect_ex(("127.0.0.1", port)) == 0


def exchange(count: int) -> tuple[float, float]:
    model = PlcModel()
    with (
        tempfile.TemporaryDirectory() as folder,
        PlcServer(model, pty=Path(folder) / "plc", line_rate=19200) as server,
        PlcLink(PlcLinkConfig(server.url, parity="N", timeout=0.2)) as link,
    ):
        for i in range(5):
            link.exchange(Setpoints(heartbeat=i))
        times = []
        for i in range(count):
            begin = time.perf_counter()
            link.exchange(Setpoints(enable=True, speed=0.2, heartbeat=i + 10))
            times.append(time.perf_counter() - begin)
    return statistics.median(times), WIRE_BYTES * 11 / 19200


def run(args: argparse.Namespace) -> BenchReport:
    report = BenchReport("plc")
    trip, rolled, documented = watchdog()
    timeout = PlcModel().config.watchdog_timeout
    report.figures["watchdog_to_zero_setpoint"] = Figure(
        trip * 1e3, "ms", target=f"<= {timeout * 1e3:.0f} ms + one 10 ms cycle", met=trip <= timeout + 0.01 + 1e-6
    )
    report.figures["watchdog_rolled_distance"] = Figure(
        rolled,
        "m",
        baseline="documented stopping distance",
        baseline_value=documented,
        target="ratio <= 1",
        met=rolled <= documented,
    )
    try:
        delay, still = sigkill()
        report.figures["sigkill_to_zero_setpoint"] = Figure(
            delay * 1e3, "ms", target=f"<= {timeout * 1e3 + 10:.0f} ms", met=delay <= timeout + 0.01
        )
        report.figures["restart_waits_for_fresh_commands"] = Figure(
            float(still), "bool", target="1 (still until commanded, then driving)", met=still
        )
    except RuntimeError as error:
        report.figures["sigkill_to_zero_setpoint"] = Figure(None, "ms", met=False, why=str(error))
    median, wire = exchange(args.plc_exchanges)
    report.figures["exchange"] = Figure(
        median * 1e3,
        "ms",
        baseline="wire time of 50 bytes at 19200 8E1",
        baseline_value=wire * 1e3,
        target="ratio <= 1.5",
        met=median / wire <= 1.5,
    )
    report.notes.append(
        f"documented stopping distance from 1 m/s: watchdog {PlcModel().config.watchdog_timeout:g} s × 1 m/s + v²/(2 × "
        f"{PlcModel().config.motors.drive_decel} m/s²) = {documented:.2f} m"
    )
    return report
