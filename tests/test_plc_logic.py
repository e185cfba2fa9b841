"""PLC pure logic: the register map, the PLC model's cycle (fake clock), the command gate and enable sequencer."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from services.common.limits import PAPER_TRUCK
from services.plc.gate import CommandCadence
from services.plc.registers import (
    DEFAULT_MAP,
    Bit,
    Feedback,
    Register,
    RegisterMap,
    RegisterMapError,
    Setpoints,
    load_map,
)
from sim.plc.model import PlcConfig, PlcModel


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_setpoints_round_trip_in_si_units() -> None:
    setpoints = Setpoints(enable=True, estop=True, speed=-0.734, steer=1.2, heartbeat=65537)
    block, limited = setpoints.encode(DEFAULT_MAP)
    assert limited == [] and len(block) == 4
    values = DEFAULT_MAP.decode("holding", block)
    assert values["speed_setpoint"] == -0.734 and values["steer_setpoint"] == 1.2 and values["heartbeat"] == 1
    assert DEFAULT_MAP.unpack_bits("control", int(values["control"])) == {
        "enable": True,
        "fault_reset": False,
        "estop": True,
    }


def test_feedback_round_trip_with_an_i32_odometer() -> None:
    for word_order in ("big", "little"):
        rmap = RegisterMap(DEFAULT_MAP.registers, DEFAULT_MAP.bits, word_order=word_order)  # type: ignore[arg-type]
        feedback = Feedback(
            status={"ready": True, "watchdog_tripped": True},
            speed=-1.25,
            steer=-0.5,
            heartbeat_echo=65535,
            odometer=-2_000_000.001,
        )
        back = Feedback.decode(rmap, feedback.encode(rmap))
        assert back.speed == -1.25 and back.steer == -0.5 and back.heartbeat_echo == 65535
        assert back.odometer == pytest.approx(-2_000_000.001)
        assert back.status["ready"] and back.status["watchdog_tripped"] and not back.status["enabled"]


def test_setpoints_beyond_the_limits_are_clamped_and_reported() -> None:
    block, limited = Setpoints(speed=3.0, steer=-2.0).encode(DEFAULT_MAP)
    values = DEFAULT_MAP.decode("holding", block)
    assert values["speed_setpoint"] == 1.0 and values["steer_setpoint"] == -1.48
    assert sorted(limited) == ["speed_setpoint", "steer_setpoint"]


def test_the_register_maps_limits_are_the_trucks() -> None:
    """The map admits no more than the controller and the plc's gate may command: one set of limits."""
    assert DEFAULT_MAP["speed_setpoint"].limit == PAPER_TRUCK.v_max
    assert DEFAULT_MAP["steer_setpoint"].limit == PAPER_TRUCK.delta_max


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_values_never_reach_a_register(bad: float) -> None:
    with pytest.raises(ValueError, match="non-finite"):
        Setpoints(speed=bad).encode(DEFAULT_MAP)


def test_register_maps_are_validated() -> None:
    regs = list(DEFAULT_MAP.registers)
    with pytest.raises(RegisterMapError, match="overlaps"):
        RegisterMap((*regs, Register("extra", "input", 5)), DEFAULT_MAP.bits)
    with pytest.raises(RegisterMapError, match="no 'heartbeat'"):
        RegisterMap(tuple(r for r in regs if r.name != "heartbeat"), DEFAULT_MAP.bits)
    with pytest.raises(RegisterMapError, match="must be a holding register"):
        RegisterMap(
            tuple(Register("control", "input", 9) if r.name == "control" else r for r in regs), DEFAULT_MAP.bits
        )
    with pytest.raises(RegisterMapError, match="lacks bits"):
        RegisterMap(DEFAULT_MAP.registers, tuple(b for b in DEFAULT_MAP.bits if b.name != "estop"))
    with pytest.raises(RegisterMapError, match="device_id"):
        RegisterMap(DEFAULT_MAP.registers, DEFAULT_MAP.bits, device_id=0)
    with pytest.raises(RegisterMapError, match="outside 0–15"):
        RegisterMap(DEFAULT_MAP.registers, (*DEFAULT_MAP.bits, Bit("x", "status", 16)))


def test_a_map_from_a_file_for_another_plc(tmp_path: Path) -> None:
    data = DEFAULT_MAP.to_dict()
    for row in data["registers"]:
        row["address"] += 100 if row["table"] == "holding" else 200
    data["device_id"] = 7
    path = tmp_path / "map.json"
    path.write_text(json.dumps(data))
    rmap = load_map(path)
    assert rmap.device_id == 7 and rmap.span("holding") == (100, 4) and rmap.span("input") == (200, 7)
    path.write_text("{}")
    with pytest.raises(RegisterMapError, match=r"map\.json"):
        load_map(path)


def plc(clock: Clock) -> PlcModel:
    return PlcModel(PlcConfig(), clock=clock)


def write(model: PlcModel, clock: Clock, setpoints: Setpoints, cycles: int = 1) -> None:
    """Write the holding block, then run ``cycles`` PLC cycles of 10 ms."""
    block, _ = setpoints.encode(DEFAULT_MAP)
    model.write_holding(0, block)
    for _ in range(cycles):
        clock.now += 0.01
        model.step()


def drive(model: PlcModel, clock: Clock, speed: float, seconds: float, heartbeat: int = 0) -> int:
    """Write setpoints with a changing heartbeat every 50 ms (as the service does) for ``seconds``."""
    for i in range(round(seconds / 0.05)):
        heartbeat += 1
        write(model, clock, Setpoints(enable=True, speed=speed, heartbeat=heartbeat), cycles=5)
        del i
    return heartbeat


def test_enable_edge_moves_the_truck() -> None:
    clock = Clock()
    model = plc(clock)
    write(model, clock, Setpoints(enable=False, heartbeat=1))
    drive(model, clock, 1.0, 3.0, heartbeat=1)
    assert model.enabled and model.applied[0] == pytest.approx(1.0, abs=0.01)
    assert model.feedback().status["enabled"]


def test_the_simulated_battery_drains_with_the_distance_driven() -> None:
    clock = Clock()
    model = plc(clock)
    write(model, clock, Setpoints(enable=False, heartbeat=1))
    assert model.feedback().battery == 100.0
    drive(model, clock, 1.0, 4.0, heartbeat=1)
    assert model.odometer > 3.0
    assert model.feedback().battery == pytest.approx(100.0 - PlcConfig().battery_drain * model.odometer)
    assert Feedback.decode(DEFAULT_MAP, model.input_block()).battery == pytest.approx(model.battery, abs=0.05)


def test_watchdog_trips_within_timeout_plus_one_cycle_and_stops_within_the_stopping_distance() -> None:
    clock = Clock()
    model = plc(clock)
    write(model, clock, Setpoints(heartbeat=1))
    heartbeat = drive(model, clock, 1.0, 3.0, heartbeat=1)
    last_change = model.last_heartbeat_change
    position = 0.0
    trip_seen = None
    while clock.now < last_change + 3.0:  # the PC stops writing: heartbeat frozen
        clock.now += 0.01
        model.step()
        position += model.applied[0] * 0.01
        if trip_seen is None and model.target_speed == 0.0:
            trip_seen = clock.now
    assert trip_seen is not None and trip_seen - last_change <= PlcConfig().watchdog_timeout + 0.01 + 1e-9
    assert model.watchdog_tripped and not model.enabled and model.applied[0] == 0.0
    assert position <= PlcConfig().motors.stopping_distance(1.0) + 1.0 * (PlcConfig().watchdog_timeout + 0.01) + 0.01
    # Latched: new heartbeats and enable do not move it; a reset alone does not either; reset + edge does.
    write(model, clock, Setpoints(enable=True, speed=1.0, heartbeat=heartbeat + 1), cycles=20)
    assert not model.enabled and model.feedback().status["watchdog_tripped"]
    write(model, clock, Setpoints(enable=True, fault_reset=True, speed=1.0, heartbeat=heartbeat + 2), cycles=2)
    assert not model.watchdog_tripped and not model.enabled
    write(model, clock, Setpoints(enable=True, speed=1.0, heartbeat=heartbeat + 3), cycles=2)
    assert not model.enabled, "enable was already high: no fresh edge"
    write(model, clock, Setpoints(enable=False, heartbeat=heartbeat + 4), cycles=1)
    write(model, clock, Setpoints(enable=True, speed=1.0, heartbeat=heartbeat + 5), cycles=1)
    assert model.enabled


def test_estop_bit_latches_until_released_and_reset() -> None:
    clock = Clock()
    model = plc(clock)
    write(model, clock, Setpoints(heartbeat=1))
    heartbeat = drive(model, clock, 0.5, 2.0, heartbeat=1)
    write(model, clock, Setpoints(enable=True, estop=True, speed=0.5, heartbeat=heartbeat + 1), cycles=1)
    assert model.estop_latched and not model.enabled and model.target_speed == 0.0
    write(model, clock, Setpoints(enable=True, estop=True, fault_reset=True, heartbeat=heartbeat + 2), cycles=2)
    assert model.estop_latched, "a reset with the e-stop bit still set does not clear it"
    write(model, clock, Setpoints(heartbeat=heartbeat + 3), cycles=1)  # reset is an edge: drop it first
    write(model, clock, Setpoints(fault_reset=True, heartbeat=heartbeat + 3), cycles=1)
    write(model, clock, Setpoints(heartbeat=heartbeat + 4), cycles=1)
    write(model, clock, Setpoints(enable=True, speed=0.5, heartbeat=heartbeat + 5), cycles=1)
    assert not model.estop_latched and model.enabled


def test_setpoints_outside_the_plcs_limits_are_clamped_and_flagged() -> None:
    clock = Clock()
    model = plc(clock)
    raw = DEFAULT_MAP.encode("holding", {"control": 1, "speed_setpoint": 1.4, "steer_setpoint": 0.0, "heartbeat": 1})[0]
    raw[1] = 5000  # 5 m/s written raw, beyond the map's 1.0 m/s
    model.write_holding(0, raw)
    write(model, clock, Setpoints(heartbeat=0))
    model.write_holding(0, raw)
    for _ in range(400):
        clock.now += 0.01
        raw[3] = (raw[3] + 1) % 65536
        model.write_holding(0, raw)
        model.step()
    assert model.feedback().status["setpoint_limited"] and model.applied[0] == pytest.approx(1.0, abs=0.01)


def _crc16(frame: bytes) -> bytes:
    crc = 0xFFFF
    for byte in frame:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc.to_bytes(2, "little")


def test_a_reply_of_the_wrong_length_is_a_failed_exchange_not_a_crash() -> None:
    """A device server on the wire answering every read with a well-formed RTU frame holding no registers (as a
    mangled reply that still passes its CRC would): the real pymodbus client decodes it, the link refuses it."""
    import socket
    import threading

    from services.plc.link import PlcLink, PlcLinkConfig, PlcResponseError
    from services.plc.registers import Setpoints

    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]

    def serve() -> None:
        conn, _ = listener.accept()
        with conn:
            while data := conn.recv(256):
                device, function = data[0], data[1]
                # A write of several registers gets its address and quantity echoed; a read, a byte count of 0.
                body = bytes([device, 0x10]) + data[2:6] if function == 0x10 else bytes([device, function, 0])
                conn.sendall(body + _crc16(body))

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    link = PlcLink(PlcLinkConfig(f"socket://127.0.0.1:{port}", timeout=0.5, retries=0))
    try:
        link.open()
        with pytest.raises(PlcResponseError, match="0 registers in the reply"):
            link.exchange(Setpoints(heartbeat=1))
        assert link.failures == 1 and link.is_open
    finally:
        link.close()
        listener.close()


def test_cadence_holds_a_periodic_exchange_that_would_meet_the_next_command() -> None:
    cadence = CommandCadence(guard=0.003, max_hold=0.01)
    assert cadence.hold_until(0.05, 0.002) == 0.05  # no commands yet: the periodic grid
    for t in (0.0, 0.1, 0.2):
        cadence.arrived(t)
    assert cadence.interval == pytest.approx(0.1)
    # Next command expected at 0.3: a periodic exchange due at 0.299 (2 ms long) would hold the link then.
    assert cadence.hold_until(0.299, 0.002) == pytest.approx(0.303)
    assert cadence.hold_until(0.2985, 0.002) == pytest.approx(0.303)
    # Far from the expected command: on the grid.
    assert cadence.hold_until(0.25, 0.002) == 0.25
    assert cadence.hold_until(0.31, 0.002) == 0.31
    # Never put off by more than max_hold, however the numbers fall.
    wide = CommandCadence(guard=0.05, max_hold=0.01)
    for t in (0.0, 0.1):
        wide.arrived(t)
    assert wide.hold_until(0.17, 0.002) == pytest.approx(0.18)


def test_cadence_follows_a_changing_command_rate() -> None:
    cadence = CommandCadence(smoothing=0.5)
    for t in (0.0, 0.1, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45):
        cadence.arrived(t)
    assert cadence.interval is not None and 0.05 <= cadence.interval < 0.052
    # A command stream that stopped: its expected time is long past, nothing is held.
    assert cadence.hold_until(5.0, 0.002) == 5.0


def test_a_non_latching_plc_resumes_by_itself_which_is_why_the_service_must_not_trust_it() -> None:
    """The emulator's other kind of PLC: a trip clears once its cause is gone and the drive runs whenever enable
    is high, with no fresh edge (the plc service's sequencer drops enable on a fault for this reason)."""
    clock = Clock()
    model = PlcModel(PlcConfig(latching=False), clock=clock)
    heartbeat = drive(model, clock, 0.5, 2.0)
    assert model.enabled
    for _ in range(40):  # the PC stops writing: the watchdog trips
        clock.now += 0.01
        model.step()
    assert model.watchdog_tripped and not model.enabled
    write(model, clock, Setpoints(enable=True, speed=0.5, heartbeat=heartbeat + 1), cycles=2)
    assert not model.watchdog_tripped and model.enabled, "no reset, no edge: it simply resumed"
    model.inject_fault(drive=True)
    write(model, clock, Setpoints(enable=True, speed=0.5, heartbeat=heartbeat + 2), cycles=2)
    assert not model.enabled
    model.inject_fault(drive=False)
    write(model, clock, Setpoints(enable=True, speed=0.5, heartbeat=heartbeat + 3), cycles=2)
    assert model.enabled


def test_the_battery_register_is_optional() -> None:
    full = Feedback(status={"ready": True}, speed=0.5, battery=87.3)
    assert Feedback.decode(DEFAULT_MAP, full.encode(DEFAULT_MAP)).battery == pytest.approx(87.3)
    without = RegisterMap(tuple(r for r in DEFAULT_MAP.registers if r.name != "battery"), DEFAULT_MAP.bits)
    assert without.span("input") == (0, 6)
    read = Feedback.decode(without, full.encode(without))
    assert read.battery is None and read.speed == pytest.approx(0.5)
    moved = tuple(replace(r, table="holding", address=9) if r.name == "battery" else r for r in DEFAULT_MAP.registers)
    with pytest.raises(RegisterMapError, match="'battery' must be a input register"):
        RegisterMap(moved, DEFAULT_MAP.bits)
