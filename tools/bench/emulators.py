"""The bench's PLC emulators, in a process of their own (their own GIL, as a real PLC is its own machine).

Each truck's ``PlcModel`` is served on a TCP port through the real pymodbus server; one thread steps every
model on the 10 ms cycle. For each speed setpoint (a unique code per pose) the child keeps when the Modbus frame
carrying it left the plc service (every time the code is newly written, so codes may be reused), taken one of two
ways: ``"kernel"``, the kernel's receive stamp on a relay in front of the server (``tools.bench.stamping``: the
time of the service's ``send``, nothing of the emulator in it); ``"server"``, when pymodbus's receive trace sees
the bytes (before decoding; this adds the emulator's own wake-up, and costs no relay thread per truck). The bench
talks to the child over a pipe, never on the timed path.
"""

from __future__ import annotations

import contextlib
import gc
import multiprocessing
import threading
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any, Literal

from services.common.timer import LoopTimer
from services.common.zenoh_config import free_port
from services.plc.registers import DEFAULT_MAP
from sim.plc.model import PlcModel
from sim.plc.server import EventLoopThread, PlcServer
from tools.bench.stamping import StampingRelay

Stamps = Literal["kernel", "server"]
"""How a setpoint's departure is timed (see the module docstring)."""


class EmulatedPlcs:
    """PLC emulators for ``names`` in a child process; ``urls`` are what the plc services open."""

    def __init__(self, names: list[str], stamps: Stamps = "kernel") -> None:
        if stamps not in ("kernel", "server"):
            raise ValueError(f"stamps must be 'kernel' or 'server', got {stamps!r}")
        context = multiprocessing.get_context("spawn")  # the parent holds a Zenoh session: never fork it
        self._conn, child = context.Pipe()
        self.process = context.Process(target=_serve, args=(names, child, stamps), name="bench-plcs", daemon=True)
        self.process.start()
        if not self._conn.poll(60.0):
            raise RuntimeError("the PLC emulators did not start")
        self.urls: dict[str, str] = self._conn.recv()

    @property
    def pid(self) -> int:
        assert self.process.pid is not None
        return self.process.pid

    def _ask(self, *request: Any) -> Any:
        self._conn.send(request)
        return self._conn.recv()

    def all_enabled(self) -> bool:
        return bool(self._ask("enabled"))

    def arrival(self, name: str, code: int, after: float) -> float | None:
        """When speed ``code`` first reached ``name``'s PLC at or after ``after`` (wall clock, s), if it has."""
        return first_after(self._ask("arrival", name, code), after)

    def arrivals(self) -> dict[str, dict[int, list[float]]]:
        """Every truck's speed code → the times it was newly written."""
        value: dict[str, dict[int, list[float]]] = self._ask("arrivals")
        return value

    def close(self) -> None:
        if self.process.is_alive():
            with contextlib.suppress(EOFError, OSError):
                self._ask("stop")
        self.process.join(10.0)
        if self.process.is_alive():
            self.process.kill()
        self._conn.close()


def first_after(times: list[float] | None, after: float) -> float | None:
    return next((t for t in times or () if t >= after), None)


def _serve(names: list[str], conn: Connection, stamps: Stamps) -> None:
    import logging
    import time

    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)  # a fresh interpreter: the servers' shutdown noise

    loop = EventLoopThread()
    arrivals: dict[str, float | None] = dict.fromkeys(names, None)
    writes: dict[str, dict[int, list[float]]] = {name: {} for name in names}
    last_code: dict[str, int] = dict.fromkeys(names, -1)
    models: dict[str, PlcModel] = {}
    servers = []
    speed_address = DEFAULT_MAP["speed_setpoint"].address

    def trace(name: str) -> Callable[[bytes], None]:
        def on_receive(data: bytes) -> None:
            arrivals[name] = time.time()

        return on_receive

    def kernel(name: str) -> Callable[[float | None, bytes], None]:
        def on_request(stamp: float | None, data: bytes) -> None:
            arrivals[name] = stamp

        return on_request

    def hook(name: str, model: PlcModel) -> None:
        original, seen = model.write_holding, writes[name]

        def write_holding(address: int, values: list[int]) -> None:
            # The plc sends its next request only after this one's reply: the last bytes that arrived are this
            # write's frame.
            offset = speed_address - address
            if 0 <= offset < len(values) and values[offset] != last_code[name]:
                last_code[name] = values[offset]
                stamp = arrivals[name]
                if stamp is not None:
                    seen.setdefault(values[offset], []).append(stamp)
            original(address, values)

        model.write_holding = write_holding  # type: ignore[method-assign]

    urls: dict[str, str] = {}
    relays: list[StampingRelay] = []
    for name in names:
        model = PlcModel()
        hook(name, model)
        models[name] = model
        listen = ("127.0.0.1", free_port())
        server = PlcServer(
            model, listen=listen, loop=loop, run_cycle=False, on_receive=trace(name) if stamps == "server" else None
        )
        servers.append(server.start())
        urls[name] = server.url
        if stamps == "kernel":
            relays.append(StampingRelay(listen, kernel(name)))
            urls[name] = relays[-1].url
    stop = threading.Event()

    def cycle() -> None:
        timer = LoopTimer(next(iter(models.values())).config.cycle)
        timer.start()
        while not stop.is_set():
            for model in models.values():
                model.step()
            timer.wait()

    stepper = threading.Thread(target=cycle, name="bench-plc-cycle", daemon=True)
    stepper.start()
    # Stand-ins for PLCs, which have no garbage collector: a collection pausing this one interpreter would stall
    # every truck's exchange at once. What the servers set up stays frozen; the rest is short-lived.
    gc.collect()
    gc.freeze()
    gc.disable()
    conn.send(urls)
    try:
        while True:
            request = conn.recv()
            if request[0] == "enabled":
                conn.send(all(m.enabled for m in models.values()))
            elif request[0] == "arrival":
                conn.send(writes[request[1]].get(request[2]))
            elif request[0] == "arrivals":
                conn.send(writes)
            else:
                break
    except EOFError:
        pass
    stop.set()
    stepper.join(2.0)
    for relay in relays:
        relay.close()
    for server in servers:
        server.stop()
    loop.stop()
    with contextlib.suppress(OSError):
        conn.send(True)
