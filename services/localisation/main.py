"""``forkfleet localisation``: publish the NAV200's pose for one vehicle.

Examples::

    forkfleet localisation --vehicle forklift-1 --port /dev/ttyS0
    forkfleet localisation --vehicle forklift-1 --port socket://sim:4001 --rate 10 --speed-input
"""

from __future__ import annotations

import argparse
import sys

from schemas.keys import check_vehicle
from services.common.profile import add_profile_argument, load_profile
from services.common.runtime import run_service, setup_logging
from services.common.zenoh_config import add_zenoh_arguments, settings_from_args
from services.localisation.nav200.codec import OmegaScale
from services.localisation.nav200.driver import DriverConfig, SerialSettings
from services.localisation.service import LocalisationConfig, LocalisationService


def add_serial_arguments(parser: argparse.ArgumentParser) -> None:
    """Serial line and sensor settings shared with ``forkfleet nav200 probe``."""
    parser.add_argument("--port", required=True, metavar="URL", help="pyserial URL: /dev/ttyS0, socket://host:4001")
    parser.add_argument("--baud", type=int, default=19200, help="baud rate (default 19200)")
    parser.add_argument("--parity", choices=("N", "E", "O"), default="E", help="parity (default E)")
    parser.add_argument("--min-quality", type=int, default=40, help="lowest quality accepted, %% (default 40)")
    parser.add_argument("--min-reflectors", type=int, default=3, help="fewest reflectors accepted (default 3)")
    parser.add_argument(
        "--sliding-mean",
        type=int,
        default=0,
        metavar="N",
        help="enter positioning with a sliding mean over N scans (PN); 0 = plain PA",
    )
    parser.add_argument("--layer", type=int, help="reflector layer to use")
    parser.add_argument("--reply-timeout", type=float, default=0.05, help="per-attempt reply timeout, s")
    parser.add_argument(
        "--resync-quiet",
        type=float,
        default=1.0,
        help="after a timeout, s the line must be quiet before the next request (a reply later than the timeout "
        "is thrown away, not taken for a later request's; default %(default)s)",
    )
    parser.add_argument(
        "--omega-scale",
        choices=[s.value for s in OmegaScale],
        default=OmegaScale.BINARY.value,
        help="angular-rate unit of PV/Pw (the protocol leaves it open)",
    )


def driver_settings(args: argparse.Namespace) -> tuple[SerialSettings, DriverConfig]:
    for name, low, high in (("min_quality", 0, 100), ("min_reflectors", 0, 255), ("sliding_mean", 0, 255)):
        value = getattr(args, name)
        if not low <= value <= high:
            raise ValueError(f"--{name.replace('_', '-')} must be within {low}–{high}, got {value}")
    if not 0.001 <= args.reply_timeout <= 5.0:
        raise ValueError("--reply-timeout must be within 0.001–5 s")
    if not 0.0 <= args.resync_quiet <= 10.0:
        raise ValueError("--resync-quiet must be within 0–10 s")
    serial = SerialSettings(args.port, baudrate=args.baud, parity=args.parity)
    config = DriverConfig(
        reply_timeout=args.reply_timeout,
        resync_quiet=args.resync_quiet,
        min_quality=args.min_quality,
        min_reflectors=args.min_reflectors,
        sliding_mean=args.sliding_mean,
        layer=args.layer,
        omega_scale=OmegaScale(args.omega_scale),
    )
    return serial, config


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet localisation", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--vehicle", required=True, help="vehicle id")
    add_serial_arguments(parser)
    parser.add_argument("--rate", type=float, default=10.0, help="polls per second (default 10)")
    parser.add_argument("--speed-input", action="store_true", help="feed the measured speed to the sensor (PV)")
    add_profile_argument(parser)
    parser.add_argument("--log-level", default="INFO")
    add_zenoh_arguments(parser)
    return parser


def run(args: argparse.Namespace) -> int:
    setup_logging(args.log_level)
    try:
        vehicle = check_vehicle(args.vehicle)
        serial, driver = driver_settings(args)
        config = LocalisationConfig(
            vehicle, serial, driver, rate=args.rate, speed_input=args.speed_input, profile=load_profile(args.profile)
        )
    except ValueError as error:
        print(f"forkfleet localisation: {error}", file=sys.stderr)
        return 2
    settings = settings_from_args(args, f"localisation/{vehicle}")
    return run_service("localisation", vehicle, settings, lambda rt: LocalisationService(config, rt).run())


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
