"""A flood of malformed and foreign payloads on one truck's keys, at a fixed rate, from its own process: the
attacker is another machine on the bus, so it must not take the processor time of the lab process that plays
the truck's PLC and NAV200 (as a thread there, it did: the emulators answered past the plc's timeout).

    python -m tools.bench.flood ENDPOINT VEHICLE RATE

Runs until SIGTERM, then prints how many it sent.
"""

from __future__ import annotations

import signal
import sys
import threading
import time

import zenoh

from schemas import DriveCommand, now_ns
from services.common.zenoh_config import client_config


def payloads(vehicle: str) -> list[tuple[str, bytes]]:
    foreign = DriveCommand(
        stamp=now_ns(), vehicle="forklift-9", epoch=1, seq=1, v=1.0, delta=0.0, mode="global", pose_stamp=1
    ).to_json()
    return [
        (f"fleet/{vehicle}/pose", b'{"schema": "forkfleet.Pose2D", "x": "nowhere"}'),
        (f"fleet/{vehicle}/cmd", b"\x00\xff garbage"),
        (f"fleet/{vehicle}/cmd", foreign),
        (f"fleet/{vehicle}/estop", b"[1, 2, 3]"),
        (f"fleet/{vehicle}/feedback", b'{"v": 1e999}'),
    ]


def flood(session: zenoh.Session, vehicle: str, rate: float, stop: threading.Event) -> int:
    """Put ``payloads`` round and round at ``rate`` a second until ``stop``; how many were put."""
    sent, begin = 0, time.monotonic()
    items = payloads(vehicle)
    while not stop.is_set():
        for key, payload in items:
            session.put(key, payload)
            sent += 1
        ahead = sent / rate - (time.monotonic() - begin)
        if ahead > 0.002:
            stop.wait(ahead)
    return sent


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 3:
        print("usage: python -m tools.bench.flood ENDPOINT VEHICLE RATE", file=sys.stderr)
        return 2
    endpoint, vehicle, rate = args[0], args[1], float(args[2])
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with zenoh.open(client_config(endpoint)) as session:
        print("flooding", flush=True)
        sent = flood(session, vehicle, rate, stop)
    print(f"sent {sent}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
