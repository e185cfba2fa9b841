"""``forkfleet plc probe``: read a PLC over its link (and, with the drive wheel lifted, bench-test it).

Examples::

    forkfleet plc probe --port socket://127.0.0.1:5020
    forkfleet plc probe --port /dev/ttyS1 --enable --speed 0.2 --steer 0.1 --truck-is-lifted
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from services.plc.link import PlcError, PlcLink
from services.plc.main import add_link_arguments, link_config
from services.plc.registers import RegisterMapError, Setpoints
from tools.args import parse_angle, parse_float


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet plc probe", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_link_arguments(parser)
    parser.add_argument("--count", type=int, default=1, help="readings to print")
    parser.add_argument("--interval", type=float, default=0.1)
    parser.add_argument("--enable", action="store_true", help="enable the drive (needs --truck-is-lifted)")
    parser.add_argument("--reset", action="store_true", help="pulse fault reset first")
    parser.add_argument("--speed", type=parse_float, default=0.0, help="drive setpoint, m/s (needs --enable)")
    parser.add_argument("--steer", type=parse_angle, default=0.0, help="steering setpoint, rad or deg")
    parser.add_argument(
        "--truck-is-lifted",
        action="store_true",
        help="confirm the drive wheel is off the ground: required to move anything",
    )
    return parser


def run(args: argparse.Namespace) -> int:
    moving = args.enable or args.speed or args.steer or args.reset
    if moving and not args.truck_is_lifted:
        print(
            "forkfleet plc probe: --enable/--speed/--steer/--reset move the truck; confirm with --truck-is-lifted",
            file=sys.stderr,
        )
        return 2
    if (args.speed or args.steer) and not args.enable:
        print("forkfleet plc probe: --speed and --steer need --enable", file=sys.stderr)
        return 2
    try:
        config = link_config(args)
        with PlcLink(config) as link:
            heartbeat = int(time.monotonic() * 100) % 65536
            feedback = link.read()
            if args.reset:
                link.write(Setpoints(fault_reset=True, heartbeat=heartbeat))
                heartbeat += 1
            if args.enable:
                link.write(Setpoints(enable=False, heartbeat=heartbeat))
                heartbeat += 1
            for i in range(args.count):
                if args.enable or args.reset:
                    feedback = link.exchange(
                        Setpoints(
                            enable=args.enable, speed=args.speed, steer=args.steer, heartbeat=(heartbeat + i) % 65536
                        )
                    )
                else:
                    feedback = link.read()
                print(
                    json.dumps(
                        {
                            "status": feedback.status,
                            "speed": feedback.speed,
                            "steer": feedback.steer,
                            "heartbeat_echo": feedback.heartbeat_echo,
                            "odometer": feedback.odometer,
                        }
                    )
                )
                if i + 1 < args.count:
                    time.sleep(args.interval)
            if args.enable:
                link.write(Setpoints(heartbeat=(heartbeat + args.count) % 65536))
    except (PlcError, ValueError, RegisterMapError) as error:
        print(f"forkfleet plc probe: {error}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
