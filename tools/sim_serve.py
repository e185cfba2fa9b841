"""``forkfleet sim serve``: simulated trucks in real time, each with a NAV200 and a PLC emulator on TCP ports.

Examples::

    forkfleet sim serve --vehicles 2
    forkfleet sim serve --scenario fleet.json --base-port 4000 --connect tcp/router:7447
    forkfleet sim serve --site deploy/sites/warehouse.site.json --vehicles 4

Truck *i* (from 0) serves its NAV200 on ``BASE + 2i`` and its PLC (Modbus RTU over TCP) on ``BASE + 2i + 1``;
the services reach them as ``socket://HOST:PORT``, as they would a serial device server.

The trucks have bodies: a contact between two of them, or with a keep-out of ``--site``, is a collision (the
truck held as by its bumper), and each truck's protective field is its PLC's ``field_violated`` input; both are
published on ``<root>/<vehicle>/collision``. With ``--site`` the trucks start on the site's start nodes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from schemas import Collision, Pose2D, now_ns
from schemas.keys import COLLISION, TRUTH, check_vehicle
from schemas.site import KeepOut
from services.common.profile import load_profile
from services.common.runtime import ServiceRuntime, setup_logging
from services.common.site.layout import LayoutError, Site, load_site
from services.common.site.resources import ResourceTable, start_nodes
from services.common.zenoh_config import add_zenoh_arguments, settings_from_args
from sim.fleet import FleetScenario, SimFleet
from sim.floor_watch import FloorWatch

TRUTH_PERIOD = 0.1
FLOOR_PERIOD = 0.05
"""s between checks of the bodies and fields (at 1 m/s, 5 cm of travel)."""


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
    parser.add_argument("--site", type=Path, help="a site file: its keep-outs, and the trucks start on its start nodes")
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
        keep_outs: list[KeepOut] = []
        if args.site is not None:
            site = load_site(args.site)
            place_on_site(scenario, site)
            keep_outs = site.file.keep_outs()
    except (OSError, ValueError, KeyError, TypeError, LayoutError) as error:
        print(f"forkfleet sim serve: {error}", file=sys.stderr)
        return 2
    with ServiceRuntime("sim", "_", settings_from_args(args, "sim")) as runtime, SimFleet(scenario) as fleet:
        runtime.install_signal_handlers()
        floor = FloorWatch(fleet.vehicles, keep_outs)
        print(json.dumps({"ports": fleet.ports()}), flush=True)
        ticks = 0
        while not runtime.stop_event.wait(FLOOR_PERIOD):
            stamp = now_ns()
            for event in floor.step(time.monotonic()):
                runtime.health.count("field_stops" if event.kind == "field" else "collisions")
                runtime.publish(
                    COLLISION,
                    Collision(stamp=stamp, vehicle=event.vehicle, kind=event.kind, other=event.other[:64],
                              x=event.x, y=event.y),
                    vehicle=event.vehicle,
                )  # fmt: skip
            ticks += 1
            if ticks % round(TRUTH_PERIOD / FLOOR_PERIOD):
                continue
            for vehicle in fleet.vehicles:
                x, y, theta = vehicle.pose()
                runtime.publish(
                    TRUTH,
                    Pose2D(stamp=stamp, x=x, y=y, theta=theta, quality=100, reflectors=0, source="truth"),
                    vehicle=vehicle.spec.vehicle,
                )
            runtime.health.overruns = fleet.overruns
    return 0


def place_on_site(scenario: FleetScenario, site: Site) -> None:
    """Every truck on its start node (the site file's, else one ``forkfleet up`` chooses), in the node's heading."""
    profile = scenario.vehicles[0].profile
    site_map = site.map_for(profile.name)
    table = ResourceTable({profile.name: site_map}, {profile.name: profile}, site.traffic)
    names = [spec.vehicle for spec in scenario.vehicles]
    starts = start_nodes(table, site_map, names, {k: v for k, v in site.file.start_nodes.items() if k in names})
    placed = []
    for spec in scenario.vehicles:
        node = site_map.nodes.get(starts[spec.vehicle])
        if node is None:
            raise ValueError(f"{spec.vehicle}: start node {starts[spec.vehicle]!r} is not on the layout")
        heading = node.theta if node.theta is not None else (site_map.headings(node.id) or [0.0])[0]
        placed.append(replace(spec, start=(node.x, node.y, heading)))
    scenario.vehicles = placed


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
