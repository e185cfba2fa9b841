"""One connection to the NAV200 emulator: requests framed out of the byte stream, replies paced like a line."""

from __future__ import annotations

from dataclasses import dataclass, field

from services.localisation.nav200.codec import StreamDecoder
from sim.nav200.emulator import Nav200Emulator

BITS_PER_CHARACTER = 11
"""8E1: start, 8 data, parity, stop."""


@dataclass
class Nav200Session:
    """One connection to the emulator: frames requests out of the byte stream and answers each.

    ``line_rate`` (baud) paces replies as a real RS-232 line would: a reply leaves after the request's and its
    own wire time (a pty or a socket is otherwise instant). ``None`` answers as fast as the host can.
    """

    emulator: Nav200Emulator
    line_rate: int | None = None
    decoder: StreamDecoder = field(default_factory=StreamDecoder)

    def wire_time(self, n_bytes: int) -> float:
        return 0.0 if not self.line_rate else n_bytes * BITS_PER_CHARACTER / self.line_rate

    def on_bytes(self, data: bytes) -> list[tuple[float, bytes]]:
        replies = []
        for request in self.decoder.feed(data):
            wire = self.emulator.respond(request)
            if wire is not None:
                delay = self.emulator.config.latency + self.wire_time(len(request.encode()) + len(wire))
                replies.append((delay, wire))
        return replies
