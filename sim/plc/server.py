"""The PLC emulator on the wire: a pymodbus server with RTU framing, over TCP (an RTU device server) or a
pseudo-terminal, whose registers are the ``PlcModel``'s, and a thread running its 10 ms cycle.
"""

from __future__ import annotations

import asyncio
import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pymodbus import FramerType
from pymodbus.server import ModbusSerialServer
from pymodbus.simulator import DataType, SimData, SimDevice

from services.common.timer import LoopTimer
from sim.plc.model import PlcModel
from sim.serial_link import NullModem

log = logging.getLogger(__name__)
logging.getLogger("pymodbus").setLevel(logging.ERROR)
READ_HOLDING, READ_INPUT = 3, 4


class EventLoopThread:
    """One asyncio loop in a thread, shared by many Modbus servers (a simulator serving a fleet)."""

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, name="modbus-loop", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(timeout=5.0)
        self.loop.close()


class PlcServer:
    """Serve ``model`` on ``socket://HOST:PORT`` (``listen=(host, port)``) or on a pty (``pty=PATH``).

    By default it owns its asyncio loop and a thread running the 10 ms cycle; a simulator serving many trucks
    passes a shared ``loop`` and steps the models itself (``run_cycle=False``). ``on_cycle`` runs after every
    cycle this server runs. ``on_receive`` gets the request bytes as they come off the line, before pymodbus
    decodes them (the moment a setpoint has left its sender, for a latency measurement).
    """

    def __init__(
        self,
        model: PlcModel,
        listen: tuple[str, int] | None = None,
        pty: Path | None = None,
        line_rate: int | None = None,
        on_cycle: Callable[[PlcModel], None] | None = None,
        loop: EventLoopThread | None = None,
        run_cycle: bool = True,
        on_receive: Callable[[bytes], None] | None = None,
    ) -> None:
        if (listen is None) == (pty is None):
            raise ValueError("give exactly one of listen=(host, port) or pty=PATH")
        self.model = model
        self.listen = listen
        self.modem = NullModem(pty, line_rate=line_rate) if pty is not None else None
        self.on_cycle = on_cycle
        self.shared_loop = loop
        self.run_cycle = run_cycle
        self.on_receive = on_receive
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self._cycle_thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._ready = threading.Event()
        self.cycles = 0

    @property
    def url(self) -> str:
        if self.modem is not None:
            return self.modem.host_path
        assert self.listen is not None
        return f"socket://{self.listen[0]}:{self.listen[1]}"

    def _device(self) -> SimDevice:
        rmap = self.model.config.register_map
        h_first, h_count = rmap.span("holding")
        i_first, i_count = rmap.span("input")
        model = self.model

        async def action(
            function_code: int,
            start: int,
            address: int,
            count: int,
            registers: list[int],
            values: list[int] | list[bool] | None,
        ) -> None:
            if values is not None:
                model.write_holding(address, [int(v) for v in values])
            elif function_code == READ_INPUT:
                registers[:i_count] = model.input_block()
            elif function_code == READ_HOLDING:
                registers[:h_count] = model.holding_block()

        bits = [SimData(0, count=16, values=False, datatype=DataType.BITS)]
        return SimDevice(
            id=rmap.device_id,
            simdata=(
                bits,
                list(bits),
                [SimData(h_first, count=h_count, values=0, datatype=DataType.REGISTERS)],
                [SimData(i_first, count=i_count, values=0, datatype=DataType.REGISTERS)],
            ),
            action=action,
        )

    def start(self) -> PlcServer:
        if self.modem is not None:
            self.modem.start()
        port = self.modem.device_path if self.modem is not None else f"socket://{self.listen[0]}:{self.listen[1]}"  # type: ignore[index]
        device = self._device()
        self._stop.clear()
        self._ready.clear()

        async def serve() -> None:
            # A pty carries bytes, not parity bits, and Linux refuses to reconfigure one set to even parity:
            # the pty side runs 8N1 (the driver under test must open it with parity N as well).
            parity = "N" if self.modem is not None else "E"
            self._server = ModbusSerialServer(
                device,
                framer=FramerType.RTU,
                port=port,
                baudrate=19200,
                parity=parity,
                ignore_missing_devices=True,
                trace_packet=self._trace if self.on_receive is not None else None,
            )
            self._ready.set()
            await self._server.serve_forever()

        def run() -> None:
            self._loop = asyncio.new_event_loop()
            try:
                self._loop.run_until_complete(serve())
            finally:
                self._loop.close()

        if self.shared_loop is not None:
            self._loop = self.shared_loop.loop
            self._task = asyncio.run_coroutine_threadsafe(serve(), self._loop)
        else:
            self._thread = threading.Thread(target=run, name="plc-modbus", daemon=True)
            self._thread.start()
        if not self._ready.wait(5.0):
            raise RuntimeError(f"the Modbus server on {port} did not start")
        if self.run_cycle:
            self._cycle_thread = threading.Thread(target=self._cycle, name="plc-cycle", daemon=True)
            self._cycle_thread.start()
        return self

    def _trace(self, sending: bool, data: bytes) -> bytes:
        if not sending and self.on_receive is not None:
            self.on_receive(data)
        return data

    def _cycle(self) -> None:
        timer = LoopTimer(self.model.config.cycle)
        timer.start()
        while not self._stop.is_set():
            self.model.step()
            self.cycles += 1
            if self.on_cycle is not None:
                self.on_cycle(self.model)
            timer.wait()

    def stop(self) -> None:
        self._stop.set()
        if self._cycle_thread is not None:
            self._cycle_thread.join(timeout=2.0)
        if self._loop is not None and self._server is not None and self._loop.is_running():
            future = asyncio.run_coroutine_threadsafe(self._server.shutdown(), self._loop)
            try:
                future.result(timeout=5.0)
            except Exception:
                log.debug("modbus server shutdown failed", exc_info=True)
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self.modem is not None:
            self.modem.stop()

    def __enter__(self) -> PlcServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
