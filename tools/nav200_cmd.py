"""``forkfleet nav200``: tools for commissioning a NAV200.

Examples::

    forkfleet nav200 decode "02 11 50 50 C7 CF FF FF 85 1A 00 00 00 40 55 04 95"
    forkfleet nav200 probe --port /dev/ttyS0 --count 10
    forkfleet nav200 emulate --pty --pose=1,2,90deg
    forkfleet nav200 emulate --listen 127.0.0.1:4001 --dropout 0.05 --bad-bcc 0.01
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import threading
import time
from pathlib import Path

from services.localisation.main import add_serial_arguments, driver_settings
from services.localisation.nav200.codec import Nav200Error, OmegaScale, TelegramError, decode
from services.localisation.nav200.driver import Nav200Driver
from services.localisation.nav200.telegrams import describe
from sim.nav200.config import EmulatorConfig
from sim.nav200.emulator import Nav200Emulator
from sim.nav200.session import Nav200Session
from sim.serial_link import PtyLink, TcpLink
from tools.args import non_negative_float, parse_pose


def cmd_decode(args: argparse.Namespace) -> int:
    """One JSON object per telegram; a bad telegram exits non-zero with the reason."""
    status = 0
    for text in args.hex:
        try:
            raw = bytes.fromhex(text.replace(":", " "))
        except ValueError:
            print(f"forkfleet nav200 decode: {text!r} is not hex", file=sys.stderr)
            status = 1
            continue
        result = decode(raw)
        if result.telegram is None or result.skipped or result.consumed != len(raw):
            reason = (
                "bad BCC"
                if result.bad_bcc
                else (
                    "incomplete or malformed telegram"
                    if not result.skipped
                    else f"{result.skipped} bytes before the telegram"
                )
            )
            print(f"forkfleet nav200 decode: {text!r}: {reason}", file=sys.stderr)
            status = 1
            continue
        try:
            print(json.dumps(describe(result.telegram, OmegaScale(args.omega_scale))))
        except TelegramError as error:
            print(f"forkfleet nav200 decode: {text!r}: {error}", file=sys.stderr)
            status = 1
    return status


def cmd_probe(args: argparse.Namespace) -> int:
    try:
        serial, config = driver_settings(args)
    except ValueError as error:
        print(f"forkfleet nav200 probe: {error}", file=sys.stderr)
        return 2
    try:
        with Nav200Driver(serial, config) as driver:
            driver.start(deadline=time.monotonic() + 5.0)
            print(f"{serial.url}: positioning mode")
            for _ in range(args.count):
                result = driver.poll(deadline=time.monotonic() + 1.0)
                if result.position is not None:
                    p = result.position
                    print(
                        json.dumps(
                            {"x": p.x, "y": p.y, "theta": p.theta, "quality": p.quality, "reflectors": p.reflectors}
                        )
                    )
                else:
                    print(json.dumps({"no_pose": result.reason, "detail": result.detail}))
                time.sleep(args.interval)
    except Nav200Error as error:
        print(f"forkfleet nav200 probe: {error}", file=sys.stderr)
        return 1
    return 0


def _listen(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        raise argparse.ArgumentTypeError(f"--listen wants HOST:PORT, got {text!r}")
    return host or "127.0.0.1", int(port)


def cmd_emulate(args: argparse.Namespace) -> int:
    pose = args.pose
    config = EmulatorConfig(
        noise_position=args.noise_position,
        noise_heading=args.noise_heading,
        latency=args.latency,
        dropout=args.dropout,
        bad_bcc=args.bad_bcc,
        error_rate=args.error_rate,
        low_quality_rate=args.low_quality_rate,
        omega_scale=OmegaScale(args.omega_scale),
        error_mode_byte=args.error_mode_byte,
        seed=args.seed,
    )
    emulator = Nav200Emulator(config, pose_source=lambda: pose)
    line_rate = args.line_rate or None

    def factory() -> Nav200Session:
        return Nav200Session(emulator, line_rate=line_rate)

    link: PtyLink | TcpLink = PtyLink(factory, args.link) if args.pty else TcpLink(factory, *args.listen)
    stop = threading.Event()
    with link:
        where = link.path if isinstance(link, PtyLink) else link.url
        print(f"NAV200 emulator on {where}", flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            stop.wait(args.duration)
    c = emulator.counters
    print(f"requests {c.requests}, replies {c.replies}, dropped {c.dropped}, corrupted {c.corrupted}")
    return 0


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet nav200", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="action", required=True)
    dec = sub.add_parser("decode", help="decode telegrams given in hex")
    dec.add_argument("hex", nargs="+", help="one telegram per argument, hex bytes (spaces allowed)")
    dec.add_argument("--omega-scale", choices=[s.value for s in OmegaScale], default=OmegaScale.BINARY.value)
    dec.set_defaults(func=cmd_decode)
    probe = sub.add_parser("probe", help="run the start-up sequence and print poses")
    add_serial_arguments(probe)
    probe.add_argument("--count", type=int, default=5)
    probe.add_argument("--interval", type=float, default=0.1)
    probe.set_defaults(func=cmd_probe)
    emu = sub.add_parser("emulate", help="serve an emulated NAV200 on a pty or a TCP port")
    where = emu.add_mutually_exclusive_group(required=True)
    where.add_argument("--pty", action="store_true", help="serve on a pseudo-terminal (its path is printed)")
    where.add_argument("--listen", type=_listen, metavar="HOST:PORT", help="serve on a TCP port")
    emu.add_argument("--link", type=Path, help="with --pty: a stable symlink to the pty")
    emu.add_argument("--pose", type=parse_pose, default=(0.0, 0.0, 0.0), metavar="X,Y,THETA")
    emu.add_argument("--noise-position", type=non_negative_float, default=0.008, help="σ, m")
    emu.add_argument("--noise-heading", type=non_negative_float, default=0.0017453, help="σ, rad")
    emu.add_argument("--latency", type=non_negative_float, default=0.0, help="extra reply delay, s")
    emu.add_argument("--dropout", type=non_negative_float, default=0.0, help="probability of no reply")
    emu.add_argument("--bad-bcc", type=non_negative_float, default=0.0, help="probability of a corrupted reply")
    emu.add_argument("--error-rate", type=non_negative_float, default=0.0, help="probability of an error telegram")
    emu.add_argument("--low-quality-rate", type=non_negative_float, default=0.0, help="low-quality spells per s")
    emu.add_argument("--omega-scale", choices=[s.value for s in OmegaScale], default=OmegaScale.BINARY.value)
    emu.add_argument("--error-mode-byte", choices=("request", "current"), default="request")
    emu.add_argument("--line-rate", type=int, default=19200, help="pace replies at this baud rate (0: no pacing)")
    emu.add_argument("--seed", type=int, default=0)
    emu.add_argument("--duration", type=float, default=None, help="stop after S seconds (default: until Ctrl-C)")
    emu.set_defaults(func=cmd_emulate)
    return parser


def run(args: argparse.Namespace) -> int:
    code: int = args.func(args)
    return code


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
