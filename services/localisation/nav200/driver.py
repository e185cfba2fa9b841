"""NAV200 driver: a thin request/response transport over a pyserial URL on top of the pure codec.

The same code opens ``/dev/ttyS0`` on a truck, ``socket://host:4001`` on a serial device server (or the
simulator) and a pseudo-terminal path in tests.
"""

from __future__ import annotations

import logging
import termios
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any, Literal

import serial

from services.localisation.nav200.codec import Nav200Error, OmegaScale, StreamDecoder, Telegram, pack
from services.localisation.nav200.tables import BAUDRATE, BYTESIZE, ERROR_FUNCTION, PARITY, REPLY_FORMATS, STOPBITS
from services.localisation.nav200.telegrams import ErrorReply, Position, parse_error, parse_position, position_request

log = logging.getLogger(__name__)
READ_SLICE = 0.005
"""Longest a single read blocks, s: bounds how far an exchange can run past its deadline."""


class Nav200Timeout(Nav200Error, TimeoutError):
    def __init__(self, request: Telegram, attempts: int, waited: float) -> None:
        super().__init__(f"no reply to {request.mode}{request.function} after {attempts} tries ({waited * 1e3:.0f} ms)")
        self.request = request
        self.attempts = attempts


class Nav200Resyncing(Nav200Error):
    """The line is in doubt after a timeout and has not yet been quiet long enough to trust a reply again."""


class Nav200ErrorReply(Nav200Error):
    def __init__(self, request: Telegram, reply: ErrorReply) -> None:
        super().__init__(f"{request.mode}{request.function} failed: {reply.text}")
        self.request = request
        self.reply = reply


class Nav200PortError(Nav200Error):
    def __init__(self, url: str, error: Exception) -> None:
        super().__init__(f"serial port {url}: {error}")
        self.url = url


@dataclass(frozen=True)
class SerialSettings:
    url: str
    baudrate: int = BAUDRATE
    parity: str = PARITY
    bytesize: int = BYTESIZE
    stopbits: int = STOPBITS


@dataclass(frozen=True)
class DriverConfig:
    reply_timeout: float = 0.05
    """Per attempt, s (a 17-byte reply takes ≈ 10 ms at 19200 8E1)."""
    retries: int = 2
    min_quality: int = 40
    min_reflectors: int = 3
    action_radii: tuple[float, float] | None = (0.5, 30.0)
    """(r_min, r_max) in m sent with ``PO`` at start-up; ``None`` to leave the sensor's setting."""
    sliding_mean: int = 0
    """0: enter positioning with ``PA``; n > 0: ``PN n``."""
    layer: int | None = None
    speed_frame: Literal["map", "vehicle"] = "map"
    omega_scale: OmegaScale = OmegaScale.BINARY
    resync_quiet: float = 1.0
    """After an exchange times out, s the line must be quiet (nothing sent, nothing received) before the next
    request. The protocol has no transaction id: a reply delayed past its timeout would otherwise be read as the
    answer to a later request, and a pose that old published as fresh. A reply later than this still would."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.resync_quiet <= 10.0:
            raise ValueError(f"resync_quiet must be within 0–10 s, got {self.resync_quiet}")


PoseReason = Literal[
    "ok", "no_fix", "low_quality", "few_reflectors", "error_reply", "timeout", "resync", "late", "port"
]


@dataclass(frozen=True)
class PoseResult:
    """A pose, or the reason there is none."""

    position: Position | None
    reason: PoseReason
    detail: str = ""

    @property
    def valid(self) -> bool:
        return self.reason == "ok"


def judge(position: Position, config: DriverConfig) -> PoseResult:
    """The validity rules: a fix, quality ≥ threshold, enough reflectors."""
    if not position.has_fix:
        return PoseResult(None, "no_fix", f"quality code 0x{position.quality:02X}")
    if position.quality < config.min_quality:
        return PoseResult(None, "low_quality", f"quality {position.quality} < {config.min_quality}")
    if position.reflectors < config.min_reflectors:
        return PoseResult(None, "few_reflectors", f"{position.reflectors} < {config.min_reflectors} reflectors")
    return PoseResult(position, "ok")


@dataclass
class Nav200Driver:
    """Request/response exchanges with one NAV200. Use as a context manager."""

    serial_settings: SerialSettings
    config: DriverConfig = field(default_factory=DriverConfig)
    clock: Callable[[], float] = time.monotonic
    port: Any = None
    decoder: StreamDecoder = field(default_factory=lambda: StreamDecoder(REPLY_FORMATS))
    exchanges: int = 0
    timeouts: int = 0
    bytes_read: int = 0
    discarded_bytes: int = 0
    """Bytes read and thrown away while resynchronising after a timeout (late replies)."""
    in_doubt: bool = False
    """A request went unanswered: its reply may still be on its way."""
    _line_active: float = field(default=-float("inf"), repr=False)
    """Last time a request was written or a byte read, ``clock()`` s."""
    asked_at: float = -float("inf")
    """When the request of the last reply taken was written, ``clock()`` s: what the reply's pose is as old as."""

    def open(self) -> None:
        s = self.serial_settings
        try:
            self.port = serial.serial_for_url(
                s.url,
                baudrate=s.baudrate,
                parity=s.parity,
                bytesize=s.bytesize,
                stopbits=s.stopbits,
                timeout=READ_SLICE,
                write_timeout=1.0,
            )
        except (serial.SerialException, OSError, ValueError) as error:
            raise Nav200PortError(s.url, error) from error
        self.decoder.clear()
        self.in_doubt = False  # a new connection carries no reply to an old request

    def close(self) -> None:
        if self.port is not None:
            # pyserial's socket:// close() skips socket.close() when shutdown() fails on a dead peer.
            sock = getattr(self.port, "_socket", None)
            try:
                self.port.close()
                if sock is not None:
                    sock.close()
            except (serial.SerialException, OSError, termios.error):
                log.debug("closing %s failed", self.serial_settings.url)
            self.port = None

    def __enter__(self) -> Nav200Driver:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self.port is not None

    # -- exchanges -------------------------------------------------------------------------------------------
    def exchange(self, request: Telegram, expect: set[tuple[str, str]], deadline: float | None = None) -> Telegram:
        """Send ``request`` and return the first reply whose (mode, function) is in ``expect``.

        Retries up to ``config.retries`` times, never past ``deadline`` (a ``clock()`` time). An error telegram
        raises ``Nav200ErrorReply``; no reply raises ``Nav200Timeout``; a lost port raises ``Nav200PortError``.
        """
        if self.port is None:
            raise Nav200PortError(self.serial_settings.url, RuntimeError("port is not open"))
        if self.in_doubt:
            self._settle(deadline)
        started = self.clock()
        attempts = 0
        unanswered = False  # an attempt had no byte back: its reply may yet come (a corrupted one is no late one)
        payload = request.encode()
        self.exchanges += 1
        while attempts <= self.config.retries:
            now = self.clock()
            if deadline is not None and now >= deadline:
                break
            attempts += 1
            try:
                self.port.reset_input_buffer()
                self.decoder.clear()
                self.port.write(payload)
                self._line_active = asked_at = self.clock()
                read_before = self.bytes_read
                reply = self._read_reply(request, expect, now + self.config.reply_timeout, deadline)
            except Nav200Error:
                raise
            except (serial.SerialException, OSError, termios.error) as error:
                raise Nav200PortError(self.serial_settings.url, error) from error
            if reply is not None:
                self.asked_at = asked_at
                return reply
            unanswered |= self.bytes_read == read_before
            log.debug("no reply to %s%s (try %d)", request.mode, request.function, attempts)
        self.timeouts += 1
        self.in_doubt = unanswered
        raise Nav200Timeout(request, attempts, self.clock() - started)

    def _settle(self, deadline: float | None) -> None:
        """Read and discard until the line has been quiet for ``resync_quiet``; raise ``Nav200Resyncing`` if
        ``deadline`` (or, without one, twice that quiet time) comes first."""
        assert self.port is not None
        quiet = self.config.resync_quiet
        end = deadline if deadline is not None else self.clock() + 2.0 * quiet
        while self.clock() - self._line_active < quiet:
            if self.clock() >= end:
                raise Nav200Resyncing(f"line quiet {self.clock() - self._line_active:.2f} of {quiet:.2f} s")
            try:
                chunk = self.port.read(max(1, self.port.in_waiting))
            except (serial.SerialException, OSError, termios.error) as error:
                raise Nav200PortError(self.serial_settings.url, error) from error
            if chunk:
                self.discarded_bytes += len(chunk)
                self._line_active = self.clock()
        self.decoder.clear()
        self.in_doubt = False

    def _read_reply(
        self, request: Telegram, expect: set[tuple[str, str]], attempt_end: float, deadline: float | None
    ) -> Telegram | None:
        end = attempt_end if deadline is None else min(attempt_end, deadline)
        while True:
            remaining = end - self.clock()
            if remaining <= 0:
                for telegram in self.decoder.give_up_partial():
                    if self._matches(request, telegram, expect):
                        return telegram
                return None
            # The port's timeout stays at READ_SLICE (changing it reconfigures the tty every call): a read
            # returns as soon as a byte is there, and the loop checks the deadline between slices.
            chunk = self.port.read(max(1, self.port.in_waiting))
            if chunk:
                self._line_active = self.clock()
                self.bytes_read += len(chunk)
            for telegram in self.decoder.feed(chunk):
                if self._matches(request, telegram, expect):
                    return telegram

    @staticmethod
    def _matches(request: Telegram, telegram: Telegram, expect: set[tuple[str, str]]) -> bool:
        if telegram.function == ERROR_FUNCTION:
            raise Nav200ErrorReply(request, parse_error(telegram))
        return telegram.key in expect

    # -- the sensor's sequences ------------------------------------------------------------------------------
    def start(self, deadline: float | None = None) -> None:
        """Start-up: standby, action radii and layer, positioning (plain or with a sliding mean).

        ``PO`` and ``PL`` are positioning-mode commands and ``PN`` is accepted from standby only, so the
        sequence is SA, [PA, PO, PL, SA], PA | PN n.
        """
        self.exchange(pack("S", "A"), {("S", "A")}, deadline)
        if self.config.action_radii is not None or self.config.layer is not None:
            self.exchange(pack("P", "A"), {("P", "A")}, deadline)
            if self.config.action_radii is not None:
                r_min, r_max = (round(r * 1000) for r in self.config.action_radii)
                self.exchange(pack("P", "O", r_min, r_max), {("P", "O")}, deadline)
            if self.config.layer is not None:
                self.exchange(pack("P", "L", self.config.layer), {("P", "L")}, deadline)
            self.exchange(pack("S", "A"), {("S", "A")}, deadline)
        if self.config.sliding_mean > 0:
            self.exchange(pack("P", "N", self.config.sliding_mean), {("P", "A")}, deadline)
        else:
            self.exchange(pack("P", "A"), {("P", "A")}, deadline)

    def poll(self, speed: tuple[float, float, float] | None = None, deadline: float | None = None) -> PoseResult:
        """One position request (``PP``, or ``PV``/``Pw`` with the truck's speed), judged by the rules."""
        request = position_request(speed, self.config.speed_frame, self.config.omega_scale)
        try:
            reply = self.exchange(request, {("P", "P")}, deadline)
        except Nav200ErrorReply as error:
            return PoseResult(None, "error_reply", error.reply.text)
        except Nav200Timeout as error:
            return PoseResult(None, "timeout", str(error))
        except Nav200Resyncing as error:
            return PoseResult(None, "resync", str(error))
        age = self.reply_age()
        if age > self.config.reply_timeout:
            # Taken after its timeout (this process was held up while the reply waited, or on its way): the
            # pose is as old as the request, and a stale pose must not pass for a fresh one.
            return PoseResult(None, "late", f"reply taken {age * 1e3:.0f} ms after its request")
        return judge(parse_position(reply), self.config)

    def reply_age(self) -> float:
        """s since the request of the last reply taken was written: how old its pose is by now."""
        return self.clock() - self.asked_at
