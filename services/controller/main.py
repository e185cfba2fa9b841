"""``forkfleet controller``: the controller for one vehicle, or for several in one process (one Zenoh
session, a thread per vehicle; for large fleets on few cores).

Examples::

    forkfleet controller --vehicle forklift-1
    forkfleet controller --vehicle forklift-1 --settings controller.json --connect tcp/router:7447
    forkfleet controller --vehicle forklift-1 --vehicle forklift-2 --vehicle forklift-3
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from schemas import ControllerKind
from services.common.profile import add_profile_argument, load_profile
from services.common.runtime import ServiceRuntime, check_vehicles, run_services, setup_logging
from services.common.zenoh_config import add_zenoh_arguments, settings_from_args
from services.controller.config import ControllerConfig
from services.controller.service import ControllerService


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet controller", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--vehicle", required=True, action="append", help="vehicle id (repeat for several vehicles in one process)"
    )
    parser.add_argument(
        "--settings", type=Path, metavar="FILE", help="controller settings (JSON): controller, gains, options, ..."
    )
    parser.add_argument(
        "--controller", choices=[kind.value for kind in ControllerKind], help="override the configured controller"
    )
    add_profile_argument(parser)
    parser.add_argument("--log-level", default="INFO")
    add_zenoh_arguments(parser)
    return parser


def run(args: argparse.Namespace) -> int:
    setup_logging(args.log_level)
    try:
        vehicles = check_vehicles(args.vehicle)
        profile = load_profile(args.profile)
        configs = {}
        for vehicle in vehicles:
            if args.settings:
                config = ControllerConfig.from_file(args.settings, vehicle, profile)
            else:
                config = ControllerConfig(vehicle, profile=profile)
            configs[vehicle] = replace(config, controller=args.controller) if args.controller else config
    except (OSError, ValueError, TypeError) as error:
        print(f"forkfleet controller: {error}", file=sys.stderr)
        return 2
    bodies = {v: _body(c) for v, c in configs.items()}
    own = f"controller/{vehicles[0]}" if len(vehicles) == 1 else None
    return run_services("controller", bodies, settings_from_args(args, own), announce=False)


def _body(config: ControllerConfig) -> Callable[[ServiceRuntime], None]:
    return lambda runtime: ControllerService(config, runtime).run()


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
