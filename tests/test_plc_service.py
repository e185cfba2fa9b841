"""End to end: the ``forkfleet plc`` process on a real router, driving the PLC emulator (pymodbus) over TCP
and over a pty, and a plain pymodbus server standing in for a third-party PLC."""

from __future__ import annotations

import asyncio
import json
import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from pymodbus import FramerType
from pymodbus.client import ModbusTcpClient
from pymodbus.server import ModbusSerialServer
from pymodbus.simulator import DataType, SimData, SimDevice

from schemas import ActuatorFeedback, DriveCommand, EStop, Health, decode, now_ns
from services.plc.registers import DEFAULT_MAP
from sim.plc.model import PlcModel
from sim.plc.server import PlcServer
from tests.conftest import Process, free_port, wait_for

VEHICLE = "forklift-1"


class Bus:
    """The test's view of the vehicle's keys."""

    def __init__(self, session: Any) -> None:
        self.session = session
        self.feedback: list[ActuatorFeedback] = []
        self.health: list[Health] = []
        self.seq = 0
        self.subs = [
            session.declare_subscriber(
                f"fleet/{VEHICLE}/feedback",
                lambda s: self.feedback.append(decode(ActuatorFeedback, s.payload.to_bytes())),
            ),
            session.declare_subscriber(
                f"fleet/{VEHICLE}/health/plc", lambda s: self.health.append(decode(Health, s.payload.to_bytes()))
            ),
        ]

    def command(
        self,
        v: float,
        delta: float = 0.0,
        stamp: int | None = None,
        vehicle: str = VEHICLE,
        seq: int | None = None,
        epoch: int = 1,
    ) -> None:
        self.seq += 1
        cmd = DriveCommand(
            stamp=stamp or now_ns(),
            vehicle=vehicle,
            epoch=epoch,
            seq=self.seq if seq is None else seq,
            v=v,
            delta=delta,
            mode="global",
            pose_stamp=now_ns(),
        )
        self.session.put(f"fleet/{VEHICLE}/cmd", cmd.to_json())

    def stream(self, v: float, seconds: float, delta: float = 0.0) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.command(v, delta)
            time.sleep(0.1)

    def estop(self, engaged: bool, source: str = "test") -> None:
        msg = EStop(stamp=now_ns(), vehicle=VEHICLE, engaged=engaged, source=source)
        self.session.put(f"fleet/{VEHICLE}/estop", msg.to_json())

    def rejected(self, reason: str) -> int:
        return self.health[-1].rejected.get(reason, 0) if self.health else 0

    def counter(self, name: str) -> int:
        return self.health[-1].counters.get(name, 0) if self.health else 0

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


def speed_setpoint(model: PlcModel) -> float:
    return DEFAULT_MAP.decode("holding", model.holding_block())["speed_setpoint"]


@pytest.fixture(params=["tcp", "pty"])
def plc_server(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[tuple[PlcModel, PlcServer, list[str]]]:
    model = PlcModel()
    if request.param == "tcp":
        server = PlcServer(model, listen=("127.0.0.1", free_port()))
        extra: list[str] = []
    else:
        server = PlcServer(model, pty=tmp_path / "plc", line_rate=19200)
        extra = ["--parity", "N"]  # a pty carries no parity bits (see sim/plc/server.py)
    with server:
        yield model, server, extra


def start_service(spawn: Callable[..., Process], router: str, url: str, extra: list[str]) -> Process:
    return spawn("plc", "--vehicle", VEHICLE, "--port", url, "--connect", router, "--rate", "20", *extra)


@pytest.mark.timeout(120)
def test_the_service_obeys_fresh_commands_and_nothing_else(
    plc_server: tuple[PlcModel, PlcServer, list[str]], router: str, zsession: Any, spawn: Callable[..., Process]
) -> None:
    model, server, extra = plc_server
    bus = Bus(zsession)
    proc = start_service(spawn, router, server.url, extra)
    try:
        wait_for(lambda: len(bus.feedback) > 5, 15, "feedback on the bus")
        assert not model.enabled and bus.feedback[-1].setpoint_reason == "awaiting_command"
        bus.stream(0.0, 0.5)  # the first fresh command makes the enable edge
        wait_for(lambda: model.enabled, 5, "the drive enabled for a fresh command")
        bus.stream(0.5, 1.0, delta=0.2)
        assert speed_setpoint(model) == 0.5 and model.target_steer == pytest.approx(0.2)
        last = bus.feedback[-1]
        assert last.v > 0.2 and last.status.enabled and last.v_setpoint == 0.5
        wait_for(lambda: speed_setpoint(model) == 0.0, 0.25 + 0.3, "zero speed once commands stop")

        # Commands that must never reach the registers.
        bus.command(0.7, stamp=now_ns() - 1_000_000_000)
        bus.command(0.7, stamp=now_ns() + 3_600_000_000_000)
        bus.command(0.7, seq=1)  # the expired command's sequence restarts: this one is obeyed, briefly
        bus.command(0.7, vehicle="forklift-9")
        bus.command(0.7, epoch=666)  # another epoch while a non-zero command is in force
        nan = json.loads(
            DriveCommand(
                stamp=now_ns(), vehicle=VEHICLE, epoch=1, seq=10_000, v=0.7, delta=0.0, mode="global", pose_stamp=1
            ).to_json()
        )
        nan["v"] = float("nan")
        zsession.put(f"fleet/{VEHICLE}/cmd", json.dumps(nan).encode())
        zsession.put(f"fleet/{VEHICLE}/cmd", b"\x00garbage")
        bus.command(0.7, seq=0)
        wait_for(lambda: speed_setpoint(model) == 0.0, 0.25 + 0.3, "zero once the one obeyed command expires")
        wait_for(
            lambda: all(
                bus.rejected(r) >= 1
                for r in (
                    "stale",
                    "future_stamp",
                    "out_of_sequence",
                    "wrong_vehicle",
                    "epoch_busy",
                    "invalid:v:finite_number",
                    "malformed_json",
                )
            ),
            3,
            "every refused command counted by reason",
        )

        # E-stop: zero and latched in the PLC; the holder's release resets, and a fresh command re-enables.
        bus.estop(True)
        wait_for(lambda: model.estop_latched, 2, "the PLC's e-stop latched")
        bus.stream(0.5, 0.5)
        assert speed_setpoint(model) == 0.0 and not model.enabled
        bus.estop(False, source="someone-else")  # not the holder: refused, still held
        wait_for(lambda: bus.rejected("release_not_holder") >= 1, 3, "a stranger's release refused")
        assert model.estop_latched and bus.feedback[-1].estop_holds == ["test"]
        bus.estop(False)
        time.sleep(0.5)
        assert not model.estop_latched and not model.enabled, "a release alone does not enable"
        bus.stream(0.4, 0.5)
        wait_for(lambda: speed_setpoint(model) == 0.4, 2, "driving again on fresh commands")
        assert proc.proc.poll() is None
    finally:
        bus.close()
    assert proc.stop() == 0, proc.output()[-2000:]
    assert (
        speed_setpoint(model) == 0.0 and not DEFAULT_MAP.unpack_bits("control", model.holding_block()[0])["enable"]
    ), "a clean stop leaves zero speed and enable low"


@pytest.mark.timeout(60)
def test_sigkill_while_driving_trips_the_watchdog_and_a_restart_does_not_move_the_truck(
    router: str, zsession: Any, spawn: Callable[..., Process]
) -> None:
    model = PlcModel()
    with PlcServer(model, listen=("127.0.0.1", free_port())) as server:
        bus = Bus(zsession)
        try:
            proc = start_service(spawn, router, server.url, [])
            wait_for(lambda: len(bus.feedback) > 0, 15, "feedback")
            feeder = threading.Thread(target=bus.stream, args=(1.0, 4.0), daemon=True)
            feeder.start()
            wait_for(lambda: model.applied[0] > 0.95, 5, "driving at 1 m/s")
            proc.stop(signal.SIGKILL)
            killed = time.monotonic()
            wait_for(lambda: model.target_speed == 0.0, 1.0, "the drive setpoint dropped by the watchdog")
            assert model.watchdog_tripped
            assert model.trip_time is not None and model.trip_time - killed <= model.config.watchdog_timeout + 0.01
            wait_for(lambda: model.applied[0] == 0.0, 3, "standstill")
            feeder.join()
            restarted = start_service(spawn, router, server.url, [])
            wait_for(
                lambda: len(bus.feedback) > 0 and bus.feedback[-1].status.watchdog_tripped,
                15,
                "the restarted service reporting the trip",
            )
            time.sleep(1.0)
            assert not model.enabled and model.applied[0] == 0.0, "a restart alone must not move the truck"
            assert "watchdog_tripped" in bus.feedback[-1].faults
            # Fresh commands show the link is back: the trip is reset and an enable edge made for them.
            bus.stream(0.5, 1.0)
            wait_for(lambda: speed_setpoint(model) == 0.5 and model.enabled, 2, "driving on fresh commands")
            assert restarted.stop() == 0
        finally:
            bus.close()


@pytest.mark.timeout(60)
def test_garbage_bad_crcs_and_port_loss_on_the_line(
    tmp_path: Path, router: str, zsession: Any, spawn: Callable[..., Process]
) -> None:
    model = PlcModel()
    server = PlcServer(model, pty=tmp_path / "plc", line_rate=19200)
    with server:
        assert server.modem is not None
        bus = Bus(zsession)
        proc = start_service(spawn, router, server.url, ["--parity", "N"])
        try:
            wait_for(lambda: len(bus.feedback) > 0, 15, "feedback")
            bus.stream(0.0, 0.3)
            wait_for(lambda: model.enabled, 5, "enabled")
            server.modem.corrupt = 0.15
            for _ in range(20):
                server.modem.inject_noise(b"\x01\x03\xff\x00garbage")
                time.sleep(0.05)
            wait_for(lambda: bus.counter("exchange_failures") > 0, 5, "failed exchanges counted")
            # Said in the log, not only counted: without feedback the controller aborts as "plc silent", and the
            # operator must find why in the plc's log.
            proc.wait_output("WARNING services.plc.service: forklift-1: PLC exchange failed (", timeout=5)
            before = bus.counter("exchanges")
            wait_for(lambda: bus.counter("exchanges") > before + 10, 5, "exchanges continuing through the noise")
            server.modem.corrupt = 0.0
            assert proc.proc.poll() is None
            assert bus.counter("exchange_failures") > 0 and not model.enabled, "a failed exchange drops enable"
            bus.stream(0.0, 0.5)
            wait_for(lambda: model.enabled, 5, "enabled again by fresh commands")
            # The port vanishes: the PLC's watchdog trips and holds; the service reopens when it returns.
            server.modem.unplug()
            wait_for(lambda: model.watchdog_tripped, 2, "the watchdog holding the truck")
            time.sleep(0.5)
            server.modem.start()
            wait_for(lambda: bus.counter("reconnects") >= 1, 8, "the service reconnected")
            wait_for(lambda: bool(bus.feedback) and bus.feedback[-1].status.watchdog_tripped, 3, "trip reported")
            assert not model.enabled, "a reopened link does not enable by itself"
            bus.stream(0.0, 0.5)
            wait_for(lambda: model.enabled, 5, "enabled for fresh commands after the reopen")
        finally:
            bus.close()
        assert proc.stop() == 0


@pytest.mark.timeout(60)
def test_against_a_plain_pymodbus_server_standing_in_for_a_third_party_plc(
    router: str, zsession: Any, spawn: Callable[..., Process]
) -> None:
    port = free_port()
    holding, inputs = DEFAULT_MAP.span("holding"), DEFAULT_MAP.span("input")
    device = SimDevice(
        id=1,
        simdata=(
            [SimData(0, count=16, values=False, datatype=DataType.BITS)],
            [SimData(0, count=16, values=False, datatype=DataType.BITS)],
            [SimData(holding[0], count=holding[1], values=0, datatype=DataType.REGISTERS)],
            [SimData(inputs[0], count=inputs[1], values=0, datatype=DataType.REGISTERS)],
        ),
    )
    loop = asyncio.new_event_loop()
    ready = threading.Event()
    holder: dict[str, Any] = {}

    async def serve() -> None:
        holder["server"] = ModbusSerialServer(device, framer=FramerType.RTU, port=f"socket://127.0.0.1:{port}")
        ready.set()
        await holder["server"].serve_forever()

    thread = threading.Thread(target=loop.run_until_complete, args=(serve(),), daemon=True)
    thread.start()
    ready.wait(5)
    bus = Bus(zsession)
    proc = start_service(spawn, router, f"socket://127.0.0.1:{port}", [])
    client = ModbusTcpClient("127.0.0.1", port=port, framer=FramerType.RTU, timeout=0.5)
    try:
        wait_for(lambda: len(bus.feedback) > 3, 15, "feedback from the plain server")
        client.connect()

        def registers() -> dict[str, float]:
            return DEFAULT_MAP.decode("holding", client.read_holding_registers(0, count=4, device_id=1).registers)

        first = registers()["heartbeat"]
        bus.stream(0.3, 0.6, delta=-0.1)
        values = registers()
        assert values["heartbeat"] != first
        assert values["speed_setpoint"] == 0.3 and values["steer_setpoint"] == -0.1
        assert DEFAULT_MAP.unpack_bits("control", int(values["control"]))["enable"]
    finally:
        client.close()
        bus.close()
        assert proc.stop() == 0
        asyncio.run_coroutine_threadsafe(holder["server"].shutdown(), loop).result(5)
        thread.join(5)
        loop.close()
