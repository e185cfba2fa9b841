"""``forkfleet sim serve``: simulated trucks in real time, each with a NAV200 and a PLC emulator on TCP ports.

Examples::

    forkfleet sim serve --vehicles 2
    forkfleet sim serve --scenario fleet.json --base-port 4000 --connect tcp/router:7447

Truck *i* (from 0) serves its NAV200 on ``BASE + 2i`` and its PLC (Modbus RTU over TCP) on ``BASE + 2i + 1``;
the services reach them as ``socket://HOST:PORT``, as they would a serial device server.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from schemas import Pose2D, now_ns
from schemas.keys import TRUTH, check_vehicle
from services.common.profile import load_profile
from services.common.runtime import ServiceRuntime, setup_logging
from services.common.zenoh_config import add_zenoh_arguments, settings_from_args
from sim.fleet import FleetScenario, SimFleet

TRUTH_PERIOD = 0.1


def vehicle_names(count: int, names: str | None) -> list[str]:
    if names:
        listed = [check_vehicle(n.strip()) for n in names.split(",") if n.strip()]
        if len(set(listed)) != len(listed):
            raise ValueError("vehicle names must be unique")
        return listed
    return [f"forklift-{i + 1}" for i in range(count)]


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet sim serve", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--vehicles", type=int, default=2, help="number of trucks (default 2)")
    parser.add_argument("--names", help="comma-separated vehicle ids (default forklift-1 … forklift-N)")
    parser.add_argument("--scenario", type=Path, help="JSON fleet scenario: start poses, noise, disturbances")
    parser.add_argument("--host", default="127.0.0.1", help="address the emulators listen on")
    parser.add_argument("--base-port", type=int, default=4000, help="first TCP port (default 4000)")
    parser.add_argument(
        "--profile",
        action="append",
        default=[],
        metavar="[VEHICLE=]NAME|FILE",
        help="vehicle profile for every truck, or for one (repeat); default: the scenario's, else paper-truck",
    )
    parser.add_argument("--log-level", default="INFO")
    add_zenoh_arguments(parser)
    return parser


def apply_profiles(scenario: FleetScenario, options: list[str]) -> None:
    """``--profile SOURCE`` gives every truck that profile; ``--profile VEHICLE=SOURCE`` one truck."""
    names = {spec.vehicle for spec in scenario.vehicles}
    for option in options:
        vehicle, _, source = option.rpartition("=")
        if vehicle and vehicle not in names:
            raise ValueError(f"--profile {option}: no vehicle {vehicle!r} in the fleet ({', '.join(sorted(names))})")
        profile = load_profile(source)
        scenario.vehicles = [
            replace(spec, profile=profile) if vehicle in ("", spec.vehicle) else spec for spec in scenario.vehicles
        ]


def run(args: argparse.Namespace) -> int:
    setup_logging(args.log_level)
    try:
        if args.scenario:
            scenario = FleetScenario.from_file(args.scenario)
            scenario.host, scenario.base_port = args.host, args.base_port
        else:
            if not 1 <= args.vehicles <= 200:
                raise ValueError("--vehicles must be within 1–200")
            scenario = FleetScenario.default(vehicle_names(args.vehicles, args.names), args.host, args.base_port)
        for spec in scenario.vehicles:
            check_vehicle(spec.vehicle)
        apply_profiles(scenario, args.profile)
    except (OSError, ValueError, KeyError, TypeError) as error:
        print(f"forkfleet sim serve: {error}", file=sys.stderr)
        return 2
    with ServiceRuntime("sim", "_", settings_from_args(args, "sim")) as runtime, SimFleet(scenario) as fleet:
        runtime.install_signal_handlers()
        print(json.dumps({"ports": fleet.ports()}), flush=True)
        while not runtime.stop_event.wait(TRUTH_PERIOD):
            stamp = now_ns()
            for vehicle in fleet.vehicles:
                x, y, theta = vehicle.pose()
                runtime.publish(
                    TRUTH,
                    Pose2D(stamp=stamp, x=x, y=y, theta=theta, quality=100, reflectors=0, source="truth"),
                    vehicle=vehicle.spec.vehicle,
                )
            runtime.health.overruns = fleet.overruns
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
