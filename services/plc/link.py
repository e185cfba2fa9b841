"""The Modbus RTU link to the PLC, through pymodbus, opened by URL.

``socket://host:port`` reaches an RTU device server (RTU framing over TCP, as the simulator serves it);
anything else is a serial port path or pyserial URL (``/dev/ttyS0``). One exchange per cycle: write the holding
block (control word, setpoints, heartbeat) and read the input block (status, measured values, echo, odometer).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any

from pymodbus import FramerType
from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.exceptions import ConnectionException, ModbusException

from services.plc.registers import DEFAULT_MAP, Feedback, RegisterMap, RegisterMapError, Setpoints

log = logging.getLogger(__name__)
logging.getLogger("pymodbus").setLevel(logging.CRITICAL)  # failures are counted and reported by the caller


class PlcError(IOError):
    """Base of every PLC link error."""


class PlcPortError(PlcError):
    def __init__(self, url: str, detail: str) -> None:
        super().__init__(f"PLC port {url}: {detail}")
        self.url = url


class PlcResponseError(PlcError):
    """The PLC answered with an exception, or did not answer (after the retries)."""

    def __init__(self, what: str, detail: str) -> None:
        super().__init__(f"{what}: {detail}")
        self.what = what


class PlcStaleReplyError(PlcResponseError):
    """A reply that answers an earlier request (its heartbeat echo is not the one just written): RTU carries no
    transaction id, so a reply delayed past its timeout is taken for the next request's."""


@dataclass(frozen=True)
class PlcLinkConfig:
    url: str
    baudrate: int = 19200
    parity: str = "E"
    timeout: float = 0.04
    """Per Modbus transaction, s: shorter than the service's cycle."""
    retries: int = 1
    register_map: RegisterMap = DEFAULT_MAP


@dataclass
class PlcLink:
    config: PlcLinkConfig
    client: Any = None
    exchanges: int = 0
    failures: int = 0
    last_limited: list[str] = field(default_factory=list)
    echoes: bool = False
    """The PLC has echoed a heartbeat it was just sent: from then on a reply whose echo is another one is stale
    (a PLC that does not echo, such as a plain register store, is never second-guessed)."""

    def open(self) -> None:
        c = self.config
        if c.url.startswith("socket://"):
            host, _, port = c.url[len("socket://") :].rpartition(":")
            if not port.isdigit():
                raise PlcPortError(c.url, "socket:// URL needs host:port")
            client: Any = ModbusTcpClient(
                host, port=int(port), framer=FramerType.RTU, timeout=c.timeout, retries=c.retries
            )
        else:
            client = ModbusSerialClient(
                c.url, framer=FramerType.RTU, baudrate=c.baudrate, parity=c.parity, timeout=c.timeout, retries=c.retries
            )
        if not client.connect():
            client.close()
            raise PlcPortError(c.url, "cannot connect")
        self.client = client

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None

    @property
    def is_open(self) -> bool:
        return self.client is not None

    def __enter__(self) -> PlcLink:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _call(self, what: str, method: str, *args: Any, **kwargs: Any) -> Any:
        if self.client is None:
            raise PlcPortError(self.config.url, "not open")
        try:
            response = getattr(self.client, method)(*args, device_id=self.config.register_map.device_id, **kwargs)
        except ConnectionException as error:
            self.failures += 1
            self.close()
            raise PlcPortError(self.config.url, str(error)) from error
        except (ModbusException, OSError) as error:
            self.failures += 1
            raise PlcResponseError(what, str(error)) from error
        if response.isError():
            self.failures += 1
            raise PlcResponseError(what, str(response))
        return response

    def write(self, setpoints: Setpoints) -> list[str]:
        """Write the holding block; returns the setpoints that had to be clamped to the map's limits."""
        block, limited = setpoints.encode(self.config.register_map)
        first, _ = self.config.register_map.span("holding")
        self._call("write setpoints", "write_registers", first, block)
        self.last_limited = limited
        return limited

    def read(self) -> Feedback:
        first, count = self.config.register_map.span("input")
        response = self._call("read feedback", "read_input_registers", first, count=count)
        registers = list(getattr(response, "registers", None) or [])
        if len(registers) != count:
            # A reply the wire mangled into another length (or a stray frame that passed its CRC): a failed
            # exchange, never a crash.
            self.failures += 1
            raise PlcResponseError("read feedback", f"{len(registers)} registers in the reply, expected {count}")
        try:
            return Feedback.decode(self.config.register_map, registers)
        except (RegisterMapError, ValueError) as error:
            self.failures += 1
            raise PlcResponseError("read feedback", str(error)) from error

    def exchange(self, setpoints: Setpoints) -> Feedback:
        """One cycle's exchange: write setpoints and heartbeat, read status and measured values.

        ``PlcStaleReplyError`` when the reply echoes another heartbeat than this one, once the PLC echoes."""
        self.write(setpoints)
        feedback = self.read()
        expected = setpoints.heartbeat % 65536
        if feedback.heartbeat_echo == expected:
            self.echoes = self.echoes or expected != 0  # a PLC that does not echo reads 0 throughout
        elif self.echoes:
            self.failures += 1
            raise PlcStaleReplyError("read feedback", f"heartbeat echo {feedback.heartbeat_echo}, sent {expected}")
        self.exchanges += 1
        return feedback
