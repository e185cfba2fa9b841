"""``forkfleet plc``: the actuation service for one vehicle, or for several in one process (a ``--port`` per
``--vehicle``, in the same order; one Zenoh session, a thread per vehicle).

Examples::

    forkfleet plc --vehicle forklift-1 --port /dev/ttyS1
    forkfleet plc --vehicle forklift-1 --port socket://sim:5001 --rate 20
    forkfleet plc --vehicle forklift-1 --port socket://sim:4001 --vehicle forklift-2 --port socket://sim:4003
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from services.common.profile import add_profile_argument, drive_limits, load_profile
from services.common.runtime import ServiceRuntime, check_vehicles, run_services, setup_logging
from services.common.zenoh_config import add_zenoh_arguments, settings_from_args
from services.plc.link import PlcLinkConfig
from services.plc.registers import RegisterMapError, load_map, map_for
from services.plc.service import ActuationService, PlcServiceConfig


def add_link_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--port",
        required=True,
        action="append",
        metavar="URL",
        help="serial port or pyserial URL; socket://host:port for an RTU device server (one per --vehicle)",
    )
    parser.add_argument("--baud", type=int, default=19200, help="baud rate (default 19200)")
    parser.add_argument("--parity", choices=("N", "E", "O"), default="E", help="parity (default E)")
    parser.add_argument("--timeout", type=float, default=0.04, help="per-transaction timeout, s (default 0.04)")
    parser.add_argument("--retries", type=int, default=1, help="retries per transaction (default 1)")
    parser.add_argument(
        "--register-map", type=Path, help="JSON register map for a PLC with another layout (default: the profile's)"
    )
    add_profile_argument(parser)


def link_config(args: argparse.Namespace, port: str | None = None) -> PlcLinkConfig:
    if not 0.001 <= args.timeout <= 2.0:
        raise ValueError("--timeout must be within 0.001–2 s")
    if not 0 <= args.retries <= 5:
        raise ValueError("--retries must be within 0–5")
    register_map = load_map(args.register_map) if args.register_map else map_for(load_profile(args.profile))
    if port is None:
        ports = args.port if isinstance(args.port, list) else [args.port]
        if len(ports) != 1:
            raise ValueError("give one --port")
        port = ports[0]
    return PlcLinkConfig(
        port,
        baudrate=args.baud,
        parity=args.parity,
        timeout=args.timeout,
        retries=args.retries,
        register_map=register_map,
    )


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet plc", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--vehicle", required=True, action="append", help="vehicle id (repeat, each with its --port)")
    add_link_arguments(parser)
    parser.add_argument("--rate", type=float, default=20.0, help="cycles per second (default 20)")
    parser.add_argument(
        "--command-timeout", type=float, default=0.25, help="s a command is obeyed after it arrives (default 0.25)"
    )
    parser.add_argument("--log-level", default="INFO")
    add_zenoh_arguments(parser)
    return parser


def run(args: argparse.Namespace) -> int:
    setup_logging(args.log_level)
    try:
        vehicles = check_vehicles(args.vehicle)
        if len(args.port) != len(vehicles):
            raise ValueError(f"give one --port per --vehicle ({len(vehicles)} vehicles, {len(args.port)} ports)")
        if args.timeout * (args.retries + 1) * 2 >= 1.0 / args.rate + 0.5:
            raise ValueError("--timeout × tries must stay well within the cycle")
        limits = drive_limits(load_profile(args.profile))
        configs = [
            PlcServiceConfig(
                v, link_config(args, port), rate=args.rate, command_timeout=args.command_timeout, limits=limits
            )
            for v, port in zip(vehicles, args.port, strict=True)
        ]
    except (ValueError, RegisterMapError) as error:
        print(f"forkfleet plc: {error}", file=sys.stderr)
        return 2
    own = f"plc/{configs[0].vehicle}" if len(configs) == 1 else None
    return run_services("plc", {c.vehicle: _body(c) for c in configs}, settings_from_args(args, own))


def _body(config: PlcServiceConfig) -> Callable[[ServiceRuntime], None]:
    return lambda runtime: ActuationService(config, runtime).run()


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
