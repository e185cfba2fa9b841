"""``forkfleet plc emulate``: a PLC emulator (pymodbus, Modbus RTU) on a pseudo-terminal or a TCP port, with the
motors of a vehicle profile.

Examples::

    forkfleet plc emulate --listen 127.0.0.1:5020                   # RTU over TCP
    forkfleet plc emulate --pty --link /tmp/plc                      # RTU on a pseudo-terminal (8N1)
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import threading
from pathlib import Path

from services.common.profile import add_profile_argument, load_profile
from services.plc.registers import RegisterMapError, load_map, map_for
from sim.motors import MotorLimits
from sim.plc.model import PlcConfig, PlcModel
from sim.plc.server import PlcServer


def _listen(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        raise argparse.ArgumentTypeError(f"--listen wants HOST:PORT, got {text!r}")
    return host or "127.0.0.1", int(port)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet plc emulate", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--pty", action="store_true", help="serve on a pseudo-terminal (8N1); its path is printed")
    where.add_argument("--listen", type=_listen, metavar="HOST:PORT", help="serve RTU over TCP")
    parser.add_argument("--link", type=Path, help="with --pty: the stable path of the port")
    parser.add_argument("--watchdog", type=float, default=0.3, help="heartbeat watchdog, s (default 0.3)")
    parser.add_argument("--line-rate", type=int, default=19200, help="with --pty: pace bytes at this baud (0: off)")
    parser.add_argument("--register-map", type=Path, help="JSON register map (default: the profile's)")
    add_profile_argument(parser)
    parser.add_argument("--duration", type=float, help="stop after S seconds")
    return parser


def run(args: argparse.Namespace) -> int:
    try:
        profile = load_profile(args.profile)
        rmap = load_map(args.register_map) if args.register_map else map_for(profile)
        if not 0.02 <= args.watchdog <= 10.0:
            raise ValueError("--watchdog must be within 0.02–10 s")
    except (ValueError, RegisterMapError) as error:
        print(f"forkfleet plc emulate: {error}", file=sys.stderr)
        return 2
    motors = MotorLimits.for_profile(profile)
    model = PlcModel(PlcConfig(register_map=rmap, watchdog_timeout=args.watchdog, motors=motors))
    link = args.link or Path(f"/tmp/forkfleet-plc-{id(model):x}")
    server = PlcServer(model, listen=args.listen, pty=link if args.pty else None, line_rate=args.line_rate or None)
    with server:
        print(f"PLC emulator on {server.url} (device id {rmap.device_id}, watchdog {args.watchdog} s)", flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            threading.Event().wait(args.duration)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
