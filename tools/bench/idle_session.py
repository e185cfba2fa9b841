"""The idle bench's baseline: a Zenoh client session on one router, doing nothing until SIGTERM.

``python -m tools.bench.idle_session ENDPOINT`` (run by ``tools.bench.idle`` in a truck's namespace).
"""

from __future__ import annotations

import signal
import sys
import threading


def main(argv: list[str] | None = None) -> int:
    import zenoh

    from services.common.zenoh_config import client_config

    endpoint = (argv or sys.argv[1:])[0]
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    session = zenoh.open(client_config(endpoint))
    stop.wait()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
