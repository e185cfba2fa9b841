"""``forkfleet router``: a Zenoh router in a Python session (what ``zenohd`` is in docker compose).

Examples::

    forkfleet router                                   # listens on tcp/127.0.0.1:7447
    forkfleet router --listen tcp/0.0.0.0:7447
    forkfleet router --secure security                 # security/router.json5: TLS only, the fleet's ACL
    forkfleet router --secure security --listen tls/127.0.0.1:7447
    forkfleet router --wifi --uplink wlan0 --listen tcp/127.0.0.1:7447 --connect tcp/10.0.0.1:7447   # a truck's own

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

from services.common.zenoh_config import (
    DEFAULT_ENDPOINT,
    WIFI_LINK,
    apply_queue_defaults,
    parse_override,
    uplink_downsampling,
)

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
    parser.add_argument(
        "--wifi",
        action="store_true",
        help="link settings for a truck's Wi-Fi: a dead link seen in 1 s, reconnects every 0.25-1 s",
    )
    parser.add_argument(
        "--uplink",
        metavar="IFACE",
        help="a truck's router: thin its high-rate topics (pose, state, cmd, feedback, truth) to 2 Hz where they "
        "leave on IFACE, its Wi-Fi to the fleet (the onboard loop on loopback is untouched)",
    )
    parser.add_argument(
        "--cfg", action="append", default=[], type=parse_override, metavar="KEY:JSON5", help="override (repeatable)"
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
    uplink = [("downsampling", uplink_downsampling(args.uplink))] if args.uplink else []
    for key, value in [*(WIFI_LINK if args.wifi else ()), *uplink, *args.cfg]:
        try:
            config.insert_json5(key, value)
        except zenoh.ZError as error:
            print(f"forkfleet router: --cfg {key}:{value}: {error}", file=sys.stderr)
            return 2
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
