"""``forkfleet router``: a Zenoh router in a Python session (what ``zenohd`` is in docker compose).

Examples::

    forkfleet router                                   # listens on tcp/127.0.0.1:7447
    forkfleet router --listen tcp/0.0.0.0:7447
    forkfleet router --secure security                 # security/router.json5: TLS only, the fleet's ACL
    forkfleet router --secure security --listen tls/127.0.0.1:7447

With ``--config`` or ``--secure`` the file's listen endpoints stand unless ``--listen`` is given.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
from pathlib import Path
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
    parser.add_argument(
        "--secure", type=Path, metavar="DIR", help="the router.json5 that `forkfleet security init` wrote in DIR"
    )
    return parser


def run(args: argparse.Namespace) -> int:
    import zenoh

    zenoh.init_log_from_env_or("error")
    if args.secure and args.zenoh_config:
        print("forkfleet router: --secure and --config are two ways to give the file: choose one", file=sys.stderr)
        return 2
    file = str(args.secure / "router.json5") if args.secure else args.zenoh_config
    if file:
        try:
            config = zenoh.Config.from_file(file)
        except (zenoh.ZError, OSError) as error:
            print(f"forkfleet router: {file}: {error}", file=sys.stderr)
            return 2
    else:
        config = zenoh.Config()
        apply_queue_defaults(config)
    config.insert_json5("mode", '"router"')
    if args.listen or not file:
        config.insert_json5("listen/endpoints", json.dumps(args.listen or [DEFAULT_ENDPOINT]))
    listening = args.listen or json.loads(config.get_json("listen/endpoints"))
    if isinstance(listening, dict):  # Zenoh's per-mode form
        listening = listening.get("router", [])
    if args.connect:
        config.insert_json5("connect/endpoints", json.dumps(args.connect))
    config.insert_json5("scouting/multicast/enabled", "false")
    stop = threading.Event()

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    with zenoh.open(config) as session:
        print(f"zenoh router {session.zid()} listening on {', '.join(map(str, listening))}", flush=True)
        stop.wait()
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
