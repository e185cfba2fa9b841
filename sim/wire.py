"""A faulty wire in front of a serial device server: a TCP relay whose replies can be held back, and whose port
can vanish and return, for fault injection at the byte level (whatever the device's own emulator does).

``client ──► relay ──► device`` is held ``request_delay`` seconds (0: passed at once); ``device ──► relay ──►
client`` is held ``reply_delay`` seconds (each chunk keeps its place in the stream). ``stop()`` closes the port and
every connection, as a device server that loses power; ``start()`` brings it back on the same port.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections import deque


class FaultyWire:
    def __init__(self, upstream: tuple[str, int], host: str = "127.0.0.1", port: int = 0) -> None:
        self.upstream = upstream
        self.host, self.port = host, port
        self.reply_delay = 0.0
        self.request_delay = 0.0
        self._listener: socket.socket | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._sockets: list[socket.socket] = []
        self._lock = threading.Lock()

    @property
    def url(self) -> str:
        return f"socket://{self.host}:{self.port}"

    def start(self) -> FaultyWire:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind((self.host, self.port))
        listener.listen(4)
        listener.settimeout(0.1)
        self.port = listener.getsockname()[1]
        self._listener = listener
        self._stop.clear()
        self._spawn(self._accept)
        return self

    def stop(self) -> None:
        self._stop.set()
        with self._lock:
            for sock in self._sockets:
                with contextlib.suppress(OSError):
                    sock.shutdown(socket.SHUT_RDWR)
                sock.close()
            self._sockets.clear()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads.clear()
        if self._listener is not None:
            self._listener.close()
            self._listener = None

    def __enter__(self) -> FaultyWire:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _spawn(self, target: object, *args: object) -> None:
        thread = threading.Thread(target=target, args=args, daemon=True)  # type: ignore[arg-type]
        thread.start()
        self._threads.append(thread)

    def _accept(self) -> None:
        assert self._listener is not None
        while not self._stop.is_set():
            try:
                client, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            try:
                device = socket.create_connection(self.upstream, timeout=1.0)
            except OSError:
                client.close()  # the device behind the wire is gone: so is the connection
                continue
            for sock in (client, device):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                sock.settimeout(0.1)
            with self._lock:
                self._sockets += [client, device]
            self._spawn(self._pump, client, device, False)
            self._spawn(self._pump, device, client, True)

    def _send(self, target: socket.socket, data: bytes) -> None:
        """All of ``data``, however long the far side takes (a rate-limited link): a send that times out is
        tried again with what is left, not given up."""
        view = memoryview(data)
        while view and not self._stop.is_set():
            try:
                view = view[target.send(view) :]
            except TimeoutError:
                continue

    def _pump(self, source: socket.socket, target: socket.socket, reply: bool) -> None:
        """Bytes from ``source`` to ``target``, held ``reply_delay`` (replies) or ``request_delay`` (requests), as it
        is when each chunk arrives."""
        held: deque[tuple[float, bytes]] = deque()  # (due, chunk): dues never decrease, so first in is first due
        with contextlib.suppress(OSError):
            while not self._stop.is_set():
                now = time.monotonic()
                while held and held[0][0] <= now:
                    self._send(target, held.popleft()[1])
                try:
                    data = source.recv(4096)
                except TimeoutError:
                    continue
                if not data:
                    break
                delay = self.reply_delay if reply else self.request_delay
                if delay > 0 or held:  # (behind held bytes even when the delay has just been lifted)
                    due = time.monotonic() + delay
                    held.append((max(due, held[-1][0]) if held else due, data))  # never before an earlier chunk
                    source.settimeout(0.005)  # wake to send what falls due
                else:
                    self._send(target, data)
        for sock in (source, target):
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
