"""``forkfleet controller``: the hybrid controller for one vehicle.

Examples::

    forkfleet controller --vehicle forklift-1
    forkfleet controller --vehicle forklift-1 --config controller.json --connect tcp/router:7447
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from schemas.keys import check_vehicle
from services.common.runtime import run_service, setup_logging
from services.common.zenoh_config import add_zenoh_arguments, settings_from_args
from services.controller.goals import ControllerConfig
from services.controller.service import ControllerService


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet controller", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--vehicle", required=True, help="vehicle id")
    parser.add_argument("--config", type=Path, help="controller settings (JSON): controller, gains, options, ...")
    parser.add_argument(
        "--controller", choices=("hybrid", "global", "robust"), help="override the configured controller"
    )
    parser.add_argument("--log-level", default="INFO")
    add_zenoh_arguments(parser)
    return parser


def run(args: argparse.Namespace) -> int:
    setup_logging(args.log_level)
    try:
        vehicle = check_vehicle(args.vehicle)
        config = ControllerConfig.from_file(args.config, vehicle) if args.config else ControllerConfig(vehicle)
        if args.controller:
            config = replace(config, controller=args.controller)
    except (OSError, ValueError, TypeError) as error:
        print(f"forkfleet controller: {error}", file=sys.stderr)
        return 2
    return run_service("controller", vehicle, settings_from_args(args), lambda rt: ControllerService(config, rt).run())


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
