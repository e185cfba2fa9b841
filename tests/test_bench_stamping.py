"""The latency bench's stamping relay, on real loopback sockets: bytes pass both ways unchanged, every request is
stamped by the kernel between its ``send`` and its reply, and a closed connection is accepted again."""

from __future__ import annotations

import socket
import threading
import time

from tools.bench.stamping import StampingRelay, kernel_stamp


def echo_server() -> tuple[socket.socket, tuple[str, int]]:
    listener = socket.create_server(("127.0.0.1", 0))

    def serve() -> None:
        while True:
            try:
                conn, _ = listener.accept()
            except OSError:
                return
            with conn:
                while data := conn.recv(4096):
                    conn.sendall(data[::-1])

    threading.Thread(target=serve, daemon=True).start()
    return listener, listener.getsockname()


def test_relay_stamps_each_request_between_its_send_and_its_reply() -> None:
    listener, address = echo_server()
    seen: list[tuple[float | None, bytes]] = []
    relay = StampingRelay(address, lambda stamp, data: seen.append((stamp, data)))
    try:
        for round_ in range(2):  # the second round is a new connection: the relay accepts again
            with socket.create_connection(("127.0.0.1", relay.port), timeout=2.0) as client:
                for k in range(3):
                    payload = f"request {round_}.{k}".encode()
                    sent = time.time()
                    client.sendall(payload)
                    assert client.recv(4096) == payload[::-1]
                    replied = time.time()
                    stamp, data = seen[-1]
                    assert data == payload
                    assert stamp is not None and sent - 1e-3 <= stamp <= replied
        assert len(seen) == 6
        assert relay.url == f"socket://127.0.0.1:{relay.port}"
    finally:
        relay.close()
        listener.close()


def test_kernel_stamp_ignores_other_ancillary_data() -> None:
    assert kernel_stamp([]) is None
    assert kernel_stamp([(socket.SOL_SOCKET, 1, b"\0" * 16)]) is None


def test_relay_closes_a_client_when_its_upstream_is_gone() -> None:
    gone = socket.create_server(("127.0.0.1", 0))
    address = gone.getsockname()
    gone.close()  # nothing listens there any more
    relay = StampingRelay(address, lambda stamp, data: None)
    try:
        with socket.create_connection(("127.0.0.1", relay.port), timeout=2.0) as client:
            assert client.recv(4096) == b""  # closed by the relay, which keeps serving
        with socket.create_connection(("127.0.0.1", relay.port), timeout=2.0) as client:
            assert client.recv(4096) == b""
    finally:
        relay.close()
