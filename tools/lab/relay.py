"""A truck's Wi-Fi latency, which the kernel here cannot add (no ``netem``): a TCP relay on the fleet server
between a truck's router and the fleet's, holding each direction the delay its control file names.

    python -m tools.lab.relay --listen 10.77.0.1:7460 --upstream 127.0.0.1:7447 --control lab/relay/forklift-1

The control file holds a one-way delay in milliseconds (missing or empty: none); ``forkfleet lab delay`` writes
it and the relay reads it every 0.1 s, so a change applies to what arrives from then on.
"""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path
from types import FrameType

from sim.wire import FaultyWire

POLL = 0.1
MAX_DELAY_MS = 10_000.0


def read_delay(control: Path) -> float:
    """The one-way delay in s the control file names (0 when it is missing, empty or not a number in range)."""
    try:
        text = control.read_text().strip()
        ms = float(text) if text else 0.0
    except (OSError, ValueError):
        return 0.0
    return ms / 1000.0 if 0.0 <= ms <= MAX_DELAY_MS else 0.0


def endpoint(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.lab.relay", description=__doc__)
    parser.add_argument("--listen", type=endpoint, required=True, metavar="HOST:PORT")
    parser.add_argument("--upstream", type=endpoint, required=True, metavar="HOST:PORT")
    parser.add_argument("--control", type=Path, required=True, metavar="FILE")
    args = parser.parse_args(argv)
    stop = threading.Event()

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    with FaultyWire(args.upstream, *args.listen) as wire:
        print(f"relay {args.listen[0]}:{wire.port} -> {args.upstream[0]}:{args.upstream[1]}", flush=True)
        while not stop.wait(POLL):
            wire.request_delay = wire.reply_delay = read_delay(args.control)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
