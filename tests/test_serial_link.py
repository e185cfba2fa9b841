"""The emulators' serial links: a stopped link writes nothing more, to its port or to anyone else's."""

from __future__ import annotations

import os
import select
import time
import tty
from pathlib import Path

from sim.serial_link import PtyLink


class Backlogged:
    """A device with replies still queued: ten, half a second apart."""

    def on_bytes(self, data: bytes) -> list[tuple[float, bytes]]:
        return [(0.5, b"X")] * 10


class Silent:
    def on_bytes(self, data: bytes) -> list[tuple[float, bytes]]:
        return []


def read_for(path: str, seconds: float, send: bytes = b"") -> bytes:
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    try:
        tty.setraw(fd)
        if send:
            os.write(fd, send)
        got = b""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ready, _, _ = select.select([fd], [], [], 0.05)
            if ready:
                got += os.read(fd, 100)
        return got
    finally:
        os.close(fd)


def test_a_stopped_pty_never_writes_into_the_next_one(tmp_path: Path) -> None:
    """A link stopped with replies queued used to close its fds under its still-sleeping thread; the next pty
    took the same fd numbers and the old thread's replies came out of it (a later test's driver read them)."""
    old = PtyLink(Backlogged, tmp_path / "old").start()
    assert read_for(old.path, 0.7, send=b"go") == b"X"  # the first queued reply, then stop with 9 to come
    old.stop()
    with PtyLink(Silent, tmp_path / "new") as new:
        assert read_for(new.path, 2.0) == b""
