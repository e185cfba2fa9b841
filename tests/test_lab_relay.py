"""The lab's delay relay: a real TCP echo server behind it, each direction held, the stream kept in order when
the delay changes mid-stream, and its control file read forgivingly."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from sim.wire import FaultyWire
from tools.lab.relay import read_delay


@pytest.fixture
def echo() -> Iterator[tuple[str, int]]:
    server = socket.create_server(("127.0.0.1", 0))
    server.settimeout(0.2)
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except TimeoutError:
                continue
            with conn:
                while data := conn.recv(4096):
                    conn.sendall(data)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield server.getsockname()
    stop.set()
    thread.join(2.0)
    server.close()


def read_exactly(sock: socket.socket, n: int) -> bytes:
    out = b""
    while len(out) < n:
        chunk = sock.recv(n - len(out))
        assert chunk, "the relay closed the connection"
        out += chunk
    return out


def test_each_direction_is_held_and_the_stream_keeps_its_order(echo: tuple[str, int]) -> None:
    with FaultyWire(echo) as wire, socket.create_connection(("127.0.0.1", wire.port), timeout=5.0) as client:
        wire.request_delay = wire.reply_delay = 0.15
        began = time.monotonic()
        client.sendall(b"ping")
        assert read_exactly(client, 4) == b"ping"
        assert time.monotonic() - began >= 0.3, "held 0.15 s each way"
        sent = b"".join(f"{i:04d}".encode() for i in range(200))
        for i in range(0, len(sent), 40):
            client.sendall(sent[i : i + 40])
            if i == 400:
                wire.request_delay = wire.reply_delay = 0.0  # lifted mid-stream: what follows waits its turn
            time.sleep(0.002)
        assert read_exactly(client, len(sent)) == sent


def test_the_control_file(tmp_path: Path) -> None:
    control = tmp_path / "forklift-1.delay"
    assert read_delay(control) == 0.0  # missing
    for text, delay in (("250\n", 0.25), ("", 0.0), ("fast", 0.0), ("-5", 0.0), ("20000", 0.0), ("0", 0.0)):
        control.write_text(text)
        assert read_delay(control) == delay, text
