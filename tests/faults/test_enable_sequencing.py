"""The plc service against a PLC that does not latch its faults (it resumes as soon as the cause is gone and
``enable`` is high): after a link reopen or a fault that clears by itself, the drive is enabled again only by an
edge a fresh command asks for."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from services.plc.registers import DEFAULT_MAP
from sim.plc.model import PlcConfig, PlcModel
from sim.plc.server import PlcServer
from sim.wire import FaultyWire
from tests.conftest import Process, free_port, wait_for
from tests.test_plc_service import VEHICLE, Bus


@pytest.fixture
def non_latching() -> Iterator[tuple[PlcModel, FaultyWire]]:
    model = PlcModel(PlcConfig(latching=False))
    with PlcServer(model, listen=("127.0.0.1", free_port())) as server:
        assert server.listen is not None
        with FaultyWire(server.listen) as wire:
            yield model, wire


def enable_bit(model: PlcModel) -> bool:
    control = DEFAULT_MAP.decode("holding", model.holding_block())["control"]
    return DEFAULT_MAP.unpack_bits("control", int(control))["enable"]


def stays(predicate: Callable[[], bool], seconds: float) -> bool:
    """``predicate`` holds at every check for ``seconds`` (a property over time, not a wait)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if not predicate():
            return False
        threading.Event().wait(0.01)
    return True


@pytest.mark.timeout(90)
def test_no_enable_after_a_reopen_or_a_self_clearing_fault_without_a_fresh_command(
    non_latching: tuple[PlcModel, FaultyWire], router: str, zsession: Any, spawn: Callable[..., Process]
) -> None:
    model, wire = non_latching
    bus = Bus(zsession)
    service = spawn("plc", "--vehicle", VEHICLE, "--port", wire.url, "--connect", router)
    try:
        wait_for(lambda: len(bus.feedback) > 3, 15, "feedback")
        bus.stream(0.3, 0.5)
        wait_for(lambda: model.enabled, 3, "enabled by fresh commands")
        # The wire goes: the watchdog trips; the wire returns, the trip clears by itself on the first heartbeat,
        # and this PLC would drive again on the old enable bit. The service's first writes keep enable low.
        wire.stop()
        wait_for(lambda: model.watchdog_tripped, 2, "the watchdog trip")
        wire.start()
        wait_for(lambda: bus.counter("reconnects") >= 1 and not model.watchdog_tripped, 10, "the link back")
        assert stays(lambda: not model.enabled, 1.0), "enabled after a reopen with no command"
        bus.stream(0.3, 0.5)
        wait_for(lambda: model.enabled, 3, "enabled for fresh commands")
        # A drive fault that clears by itself while no command comes. (Once the service has seen it, it drops
        # enable; a fault shorter than one exchange no service could see.)
        model.inject_fault(drive=True)
        wait_for(lambda: bool(bus.feedback) and bus.feedback[-1].status.drive_fault, 2, "the fault reported")
        wait_for(lambda: not enable_bit(model), 2, "enable dropped by the service")
        model.inject_fault(drive=False)
        assert stays(lambda: not model.enabled, 1.0), "enabled after a self-clearing fault with no command"
        bus.stream(0.3, 0.5)
        wait_for(lambda: model.enabled, 3, "enabled for fresh commands")
        assert service.proc.poll() is None
    finally:
        bus.close()
    assert service.stop() == 0
