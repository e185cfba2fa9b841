"""Serve a byte-stream device (an emulator) on a pseudo-terminal or a TCP port, like a real serial line or a
serial device server. The device side is a factory of per-connection sessions: ``bytes in -> replies out``.

A pty is put in raw mode and published under a stable symlink, so a test can make the port vanish and return
at the same path (as a USB adapter does under ``/dev/serial/by-id``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import socket
import threading
import tty
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

log = logging.getLogger(__name__)


class ByteSession(Protocol):
    def on_bytes(self, data: bytes) -> list[tuple[float, bytes]]:
        """Replies to the bytes received so far, each with the delay before it is written."""
        ...


SessionFactory = Callable[[], ByteSession]


def _ended(thread: threading.Thread | None, timeout: float = 2.0) -> bool:
    """Wait for a link's thread; ``False`` if it is still running (its fds must then stay open)."""
    if thread is None:
        return True
    thread.join(timeout=timeout)
    if thread.is_alive():
        log.warning("%s did not stop within %.1f s: its pty left open", thread.name, timeout)
        return False
    return True


def close_fds(*fds: int | None) -> None:
    """Close raw fds once nothing can use them: a number closed under a live thread is soon another pty's."""
    for fd in fds:
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)


class PtyLink:
    """A pseudo-terminal whose slave end is the device's port; ``path`` is a stable symlink to it."""

    def __init__(self, factory: SessionFactory, link: Path | None = None) -> None:
        self.factory = factory
        self.link = link
        self._master: int | None = None
        self._slave: int | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    @property
    def path(self) -> str:
        if self.link is not None:
            return str(self.link)
        assert self._slave is not None
        return os.ttyname(self._slave)

    def start(self) -> PtyLink:
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        self._master, self._slave = master, slave
        if self.link is not None:
            tmp = self.link.with_suffix(".tmp")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            tmp.symlink_to(os.ttyname(slave))
            tmp.replace(self.link)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="pty-link", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Close the pty: the port vanishes (a client's reads and writes fail)."""
        self._stop.set()
        if _ended(self._thread):
            close_fds(self._master, self._slave)
        self._master = self._slave = None
        if self.link is not None:
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()

    def __enter__(self) -> PtyLink:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        session = self.factory()
        master = self._master
        assert master is not None
        while not self._stop.is_set():
            ready, _, _ = select.select([master], [], [], 0.05)
            if not ready:
                continue
            try:
                data = os.read(master, 4096)
            except OSError:
                return
            for delay, reply in session.on_bytes(data):
                if self._stop.wait(delay):
                    return  # never write after stop(): the fd may be closed, or reused by another pty
                try:
                    os.write(master, reply)
                except OSError:
                    return


class TcpLink:
    """A TCP port serving one session per connection (a serial device server, RFC 2217 without the options)."""

    def __init__(self, factory: SessionFactory, host: str = "127.0.0.1", port: int = 0) -> None:
        self.factory = factory
        self.host = host
        self.port = port
        self._server: socket.socket | None = None
        self._threads: list[threading.Thread] = []
        self._connections: list[socket.socket] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()

    @property
    def url(self) -> str:
        return f"socket://{self.host}:{self.port}"

    def start(self) -> TcpLink:
        server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind((self.host, self.port))
        server.listen(4)
        server.settimeout(0.1)
        self.port = server.getsockname()[1]
        self._server = server
        self._stop.clear()
        thread = threading.Thread(target=self._accept, name=f"tcp-link-{self.port}", daemon=True)
        thread.start()
        self._threads = [thread]
        return self

    def stop(self) -> None:
        """Close the listening socket and every connection: the port vanishes."""
        self._stop.set()
        with self._lock:
            for conn in self._connections:
                with contextlib.suppress(OSError):
                    conn.shutdown(socket.SHUT_RDWR)
                conn.close()
            self._connections.clear()
        for thread in self._threads:
            thread.join(timeout=2.0)
        if self._server is not None:
            self._server.close()
            self._server = None

    def __enter__(self) -> TcpLink:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _accept(self) -> None:
        assert self._server is not None
        while not self._stop.is_set():
            try:
                conn, _ = self._server.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                self._connections.append(conn)
            thread = threading.Thread(target=self._serve, args=(conn,), daemon=True)
            thread.start()
            self._threads.append(thread)

    def _serve(self, conn: socket.socket) -> None:
        session = self.factory()
        conn.settimeout(0.1)
        with contextlib.suppress(OSError):
            while not self._stop.is_set():
                try:
                    data = conn.recv(4096)
                except TimeoutError:
                    continue
                if not data:
                    break
                for delay, reply in session.on_bytes(data):
                    if self._stop.wait(delay):
                        break
                    conn.sendall(reply)
        with self._lock:
            if conn in self._connections:
                self._connections.remove(conn)
        conn.close()


class NullModem:
    """Two pseudo-terminals joined like a null-modem cable, for a device that opens a port path itself.

    ``device_path`` is for the emulated device (a pymodbus serial server), ``host_path`` (a stable symlink)
    for the driver under test. The bridge can pace bytes at a baud rate, corrupt bytes, inject line noise and
    make the host's port vanish and return.
    """

    def __init__(self, link: Path, line_rate: int | None = None, corrupt: float = 0.0, seed: int = 0) -> None:
        import random

        self.link = link
        self.line_rate = line_rate
        self.corrupt = corrupt
        self._rng = random.Random(seed)
        self._fds: list[int] = []
        self._device: tuple[int, int] | None = None
        self._host: tuple[int, int] | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._noise: list[bytes] = []
        self._lock = threading.Lock()
        self.forwarded = 0

    @property
    def device_path(self) -> str:
        assert self._device is not None
        return os.ttyname(self._device[1])

    @property
    def host_path(self) -> str:
        return str(self.link)

    def _pair(self) -> tuple[int, int]:
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        self._fds += [master, slave]
        return master, slave

    def start(self) -> NullModem:
        if self._device is None:
            self._device = self._pair()
        self._host = self._pair()
        tmp = self.link.with_suffix(".tmp")
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        tmp.symlink_to(os.ttyname(self._host[1]))
        tmp.replace(self.link)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="null-modem", daemon=True)
        self._thread.start()
        return self

    def unplug(self) -> None:
        """The host's port vanishes (its pty closes); the device side stays, as a PLC does."""
        self._stop.set()
        ended = _ended(self._thread)
        if self._host is not None:
            for fd in self._host:
                if ended:
                    close_fds(fd)
                self._fds.remove(fd)
            self._host = None
        with contextlib.suppress(FileNotFoundError):
            self.link.unlink()

    def stop(self) -> None:
        self.unplug()
        if _ended(self._thread):
            close_fds(*self._fds)
        self._fds.clear()
        self._device = None

    def inject_noise(self, data: bytes) -> None:
        """Line noise that reaches the host (the driver) before the next bytes from the device."""
        with self._lock:
            self._noise.append(data)

    def __enter__(self) -> NullModem:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _forward(self, source: int, target: int, to_host: bool) -> bool:
        try:
            data = os.read(source, 4096)
        except OSError:
            return False
        if self.line_rate and self._stop.wait(len(data) * 11 / self.line_rate):
            return False
        if self.corrupt and self._rng.random() < self.corrupt:
            index = self._rng.randrange(len(data))
            data = data[:index] + bytes([data[index] ^ 0x55]) + data[index + 1 :]
        if to_host:
            with self._lock:
                noise, self._noise = b"".join(self._noise), []
            data = noise + data
        try:
            os.write(target, data)
        except OSError:
            return False
        self.forwarded += len(data)
        return True

    def _run(self) -> None:
        assert self._device is not None and self._host is not None
        device, host = self._device[0], self._host[0]
        while not self._stop.is_set():
            ready, _, _ = select.select([device, host], [], [], 0.05)
            for fd in ready:
                ok = self._forward(fd, host, True) if fd == device else self._forward(fd, device, False)
                if not ok:
                    return
