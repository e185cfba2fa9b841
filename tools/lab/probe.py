"""An onboard probe for the lab's benchmarks: a Zenoh session on a truck's own router that stamps every pose and
command of the truck as it arrives (its callback, this process's monotonic clock) and, on SIGTERM, writes
``pose_stamp → (pose arrival, command arrival)`` pairs as JSON lines.

Run in the truck's namespace by ``tools.bench.lab``: ``python -m tools.lab.probe VEHICLE OUT``.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Any


def main(argv: list[str] | None = None) -> int:
    import zenoh

    from services.common.zenoh_config import client_config

    vehicle, out = (argv or sys.argv[1:])[:2]
    poses: dict[int, int] = {}
    commands: list[tuple[int, int]] = []
    lock = threading.Lock()

    def on_pose(sample: Any) -> None:
        at = time.monotonic_ns()
        stamp = json.loads(sample.payload.to_bytes())["stamp"]
        with lock:
            poses[stamp] = at

    def on_command(sample: Any) -> None:
        at = time.monotonic_ns()
        stamp = json.loads(sample.payload.to_bytes())["pose_stamp"]
        with lock:
            commands.append((stamp, at))

    stop = threading.Event()

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    with zenoh.open(client_config("tcp/127.0.0.1:7447")) as session:
        subscribers = [
            session.declare_subscriber(f"fleet/{vehicle}/pose", on_pose),
            session.declare_subscriber(f"fleet/{vehicle}/cmd", on_command),
        ]
        print(f"probe ready ({len(subscribers)} subscribers)", flush=True)
        stop.wait()
    with lock, Path(out).open("w") as stream:
        for stamp, at in commands:
            if stamp in poses:
                stream.write(json.dumps({"pose_stamp": stamp, "pose": poses[stamp], "cmd": at}) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
