"""A TCP relay that stamps every segment it receives with the kernel's receive time (``SO_TIMESTAMPNS``).

Between a plc service and its PLC emulator it tells when a request left the service: on loopback the kernel
stamps a segment while the sender's ``send`` runs, so the stamp carries neither this relay's nor the emulator's
wake-up. Each received chunk is handed to ``on_request(stamp, data)`` before it is forwarded (``stamp`` is ``None``
if the kernel gave none); replies go back unstamped. One connection at a time; a closed connection is accepted again.
"""

from __future__ import annotations

import contextlib
import selectors
import socket
import struct
import threading
from collections.abc import Callable

SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
"""Linux's value; Python's socket module does not export the constant."""
_TIMESPEC = struct.Struct("@qq")
_ANCILLARY = socket.CMSG_SPACE(_TIMESPEC.size)


def kernel_stamp(ancillary: list[tuple[int, int, bytes]]) -> float | None:
    """The receive time (s, wall clock) from ``recvmsg``'s ancillary data, if the kernel gave one."""
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
            seconds, nanoseconds = _TIMESPEC.unpack_from(data)
            return float(seconds + nanoseconds * 1e-9)
    return None


class StampingRelay:
    """Listen on ``127.0.0.1:<free port>`` and relay to ``upstream`` (host, port)."""

    def __init__(self, upstream: tuple[str, int], on_request: Callable[[float | None, bytes], None]) -> None:
        self.upstream = upstream
        self.on_request = on_request
        self._listener = socket.create_server(("127.0.0.1", 0))
        # Set on the listener, so accepted connections have it from their first segment on (a request sent right
        # after connecting may arrive before the accept returns).
        self._listener.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        self._listener.settimeout(0.2)
        self.port: int = self._listener.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name=f"stamp-{self.port}", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"socket://127.0.0.1:{self.port}"

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            with client:
                try:
                    server = socket.create_connection(self.upstream, timeout=2.0)
                except OSError:
                    continue  # the emulator is gone (stopping): the client sees its connection closed
                with server:
                    server.settimeout(None)
                    self._relay(client, server)

    def _relay(self, client: socket.socket, server: socket.socket) -> None:
        for sock in (client, server):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        with selectors.DefaultSelector() as selector:
            selector.register(client, selectors.EVENT_READ)
            selector.register(server, selectors.EVENT_READ)
            while not self._stop.is_set():
                for key, _ in selector.select(timeout=0.2):
                    try:
                        if key.fileobj is client:
                            data, ancillary, _, _ = client.recvmsg(65536, _ANCILLARY)
                            if data:
                                self.on_request(kernel_stamp(ancillary), data)
                                server.sendall(data)
                        else:
                            data = server.recv(65536)
                            if data:
                                client.sendall(data)
                    except OSError:
                        return
                    if not data:
                        return

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self._listener.close()
        self._thread.join(timeout=2.0)
