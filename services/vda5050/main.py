"""``forkfleet vda5050``: the VDA 5050 gateway, so a standard master control drives forkfleet trucks over MQTT.

Each truck is a VDA 5050 vehicle on ``<interface>/v2/<manufacturer>/<vehicle id>/…``; with no ``--vehicle``
the gateway serves every truck whose services appear on the bus.

Examples::

    forkfleet vda5050 --broker mqtt://127.0.0.1:1883
    forkfleet vda5050 --broker mqtts://broker.site:8883 --ca ca.pem --username fleet --password-file pw.txt \\
        --vehicle forklift-1 --vehicle forklift-2 --connect tcp/router:7447
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

from schemas.keys import check_vehicle
from services.common.profile import load_profile
from services.common.runtime import run_service, setup_logging
from services.common.zenoh_config import add_zenoh_arguments, settings_from_args
from services.vda5050.gateway import Gateway
from services.vda5050.mqtt_link import BrokerSettings
from services.vda5050.truck import GatewaySettings

DEFAULT_BROKER = "mqtt://127.0.0.1:1883"
ENV_PASSWORD = "FORKFLEET_MQTT_PASSWORD"
_LEVEL = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
"""An interface name or manufacturer: one MQTT topic level, no wildcards."""


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet vda5050", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--broker", default=DEFAULT_BROKER, help=f"MQTT broker URL (default {DEFAULT_BROKER})")
    parser.add_argument("--interface-name", default="uagv", help="the topics' first level (default uagv)")
    parser.add_argument("--manufacturer", default="forkfleet", help="the vehicles' manufacturer (default forkfleet)")
    parser.add_argument(
        "--vehicle", action="append", default=[], metavar="ID", help="a truck to serve (repeatable; default: all)"
    )
    parser.add_argument("--map-id", default="site", help="the map the trucks localise on (default site)")
    parser.add_argument(
        "--profile", action="append", default=[], metavar="[VEHICLE=]PROFILE", help="vehicle profile (factsheet)"
    )
    mqtt = parser.add_argument_group("mqtt login and TLS")
    mqtt.add_argument("--username")
    mqtt.add_argument("--password-file", type=Path, help=f"file holding the password (or ${ENV_PASSWORD})")
    mqtt.add_argument("--ca", type=Path, help="CA certificate of the broker (turns TLS on)")
    mqtt.add_argument("--cert", type=Path, help="client certificate (mutual TLS)")
    mqtt.add_argument("--key", type=Path, help="client private key")
    mqtt.add_argument("--insecure-tls", action="store_true", help="do not check the broker's host name")
    parser.add_argument("--log-level", default="INFO")
    add_zenoh_arguments(parser)
    return parser


def _settings(args: argparse.Namespace) -> GatewaySettings:
    """The gateway's settings from the flags (``ValueError`` saying which flag is wrong)."""
    for flag, value in (("--interface-name", args.interface_name), ("--manufacturer", args.manufacturer)):
        if not _LEVEL.match(value):
            raise ValueError(f"{flag} {value!r}: one topic level of letters, digits, '_', '.', '-' (≤ 64)")
    vehicles = tuple(check_vehicle(v) for v in args.vehicle)
    password = os.environ.get(ENV_PASSWORD)
    if args.password_file is not None:
        password = args.password_file.read_text().strip()
    for flag, path in (("--ca", args.ca), ("--cert", args.cert), ("--key", args.key)):
        if path is not None and not path.is_file():
            raise ValueError(f"{flag} {path}: no such file")
    broker = BrokerSettings.from_url(
        args.broker, username=args.username, password=password, ca=args.ca, cert=args.cert, key=args.key,
        insecure=args.insecure_tls,
    )  # fmt: skip
    default, profiles = load_profile(None), {}
    for item in args.profile:
        vehicle, _, source = item.rpartition("=")
        if vehicle:
            profiles[check_vehicle(vehicle)] = load_profile(source)
        else:
            default = load_profile(source)
    return GatewaySettings(broker, args.interface_name, args.manufacturer, vehicles, args.map_id, profiles, default)


def run(args: argparse.Namespace) -> int:
    try:
        settings = _settings(args)
    except (ValueError, OSError) as problem:
        print(f"forkfleet vda5050: {problem}", file=sys.stderr)
        return 2
    setup_logging(args.log_level)
    zenoh = settings_from_args(args, "vda5050")
    return run_service("vda5050", "_", zenoh, lambda rt: Gateway(rt, settings).run(), announce=False)


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
