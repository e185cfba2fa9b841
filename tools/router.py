"""``forkfleet router``: a Zenoh router in a Python session (what ``zenohd`` is in docker compose).

Examples::

    forkfleet router                                   # listens on tcp/127.0.0.1:7447
    forkfleet router --listen tcp/0.0.0.0:7447
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading
from types import FrameType

from services.common.zenoh_config import DEFAULT_ENDPOINT, apply_queue_defaults

log = logging.getLogger(__name__)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet router", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help=f"endpoint to listen on (repeatable; default {DEFAULT_ENDPOINT})",
    )
    parser.add_argument(
        "--connect", action="append", default=[], metavar="ENDPOINT", help="another router to connect to (repeatable)"
    )
    parser.add_argument("--config", dest="zenoh_config", metavar="FILE", help="Zenoh JSON5 configuration file")
    return parser


def run(args: argparse.Namespace) -> int:
    import zenoh

    zenoh.init_log_from_env_or("error")
    if args.zenoh_config:
        config = zenoh.Config.from_file(args.zenoh_config)
    else:
        config = zenoh.Config()
        apply_queue_defaults(config)
    config.insert_json5("mode", '"router"')
    config.insert_json5("listen/endpoints", json.dumps(args.listen or [DEFAULT_ENDPOINT]))
    if args.connect:
        config.insert_json5("connect/endpoints", json.dumps(args.connect))
    config.insert_json5("scouting/multicast/enabled", "false")
    stop = threading.Event()

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    with zenoh.open(config) as session:
        print(f"zenoh router {session.zid()} listening on {', '.join(args.listen or [DEFAULT_ENDPOINT])}", flush=True)
        stop.wait()
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
