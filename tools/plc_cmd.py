"""``forkfleet plc``: the actuation service, the PLC emulator and a probe for commissioning.

Examples::

    forkfleet plc --vehicle forklift-1 --port /dev/ttyS1            # the service
    forkfleet plc emulate --listen 127.0.0.1:5020                   # RTU over TCP
    forkfleet plc emulate --pty --link /tmp/plc                      # RTU on a pseudo-terminal (8N1)
    forkfleet plc probe --port socket://127.0.0.1:5020
    forkfleet plc probe --port /dev/ttyS1 --enable --speed 0.2 --steer 0.1 --truck-is-lifted
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import threading
import time
from pathlib import Path

from services.plc.link import PlcError, PlcLink
from services.plc.main import add_link_arguments, link_config
from services.plc.registers import DEFAULT_MAP, RegisterMapError, Setpoints, load_map
from sim.motors import MotorLimits
from sim.plc.model import PlcConfig, PlcModel
from sim.plc.server import PlcServer
from tools.args import parse_angle, parse_float

RAW_ARGV = True
"""``forkfleet plc`` takes the service's flags or an action word; ``tools.cli`` passes argv through."""


def _listen(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        raise argparse.ArgumentTypeError(f"--listen wants HOST:PORT, got {text!r}")
    return host or "127.0.0.1", int(port)


def emulate(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="forkfleet plc emulate", description="a PLC emulator (pymodbus, RTU)")
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--pty", action="store_true", help="serve on a pseudo-terminal (8N1); its path is printed")
    where.add_argument("--listen", type=_listen, metavar="HOST:PORT", help="serve RTU over TCP")
    parser.add_argument("--link", type=Path, help="with --pty: the stable path of the port")
    parser.add_argument("--watchdog", type=float, default=0.3, help="heartbeat watchdog, s (default 0.3)")
    parser.add_argument("--line-rate", type=int, default=19200, help="with --pty: pace bytes at this baud (0: off)")
    parser.add_argument("--register-map", type=Path, help="JSON register map")
    parser.add_argument("--duration", type=float, help="stop after S seconds")
    args = parser.parse_args(argv)
    try:
        rmap = load_map(args.register_map) if args.register_map else DEFAULT_MAP
        if not 0.02 <= args.watchdog <= 10.0:
            raise ValueError("--watchdog must be within 0.02–10 s")
    except (ValueError, RegisterMapError) as error:
        print(f"forkfleet plc emulate: {error}", file=sys.stderr)
        return 2
    model = PlcModel(PlcConfig(register_map=rmap, watchdog_timeout=args.watchdog, motors=MotorLimits()))
    link = args.link or Path(f"/tmp/forkfleet-plc-{id(model):x}")
    server = PlcServer(model, listen=args.listen, pty=link if args.pty else None, line_rate=args.line_rate or None)
    with server:
        print(f"PLC emulator on {server.url} (device id {rmap.device_id}, watchdog {args.watchdog} s)", flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            threading.Event().wait(args.duration)
    return 0


def probe(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="forkfleet plc probe", description="read (and bench-test) a PLC")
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
    args = parser.parse_args(argv)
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
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] == "emulate":
        return emulate(args[1:])
    if args and args[0] == "probe":
        return probe(args[1:])
    from services.plc.main import main as service_main

    return service_main(args)
