"""``forkfleet profile``: show a vehicle profile, or check profile files before a truck is commissioned.

Examples::

    forkfleet profile show                              # the paper's truck, as a template to copy
    forkfleet profile show deploy/profiles/paper-truck.json
    forkfleet profile check site/reach-truck.json site/counterbalance.json
"""

from __future__ import annotations

import argparse
import json
import sys

from schemas.vehicle import PAPER_TRUCK, VehicleProfile
from services.common.profile import ProfileError, drive_limits, load_profile
from services.plc.registers import RegisterMapError, map_for


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet profile", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    commands = parser.add_subparsers(dest="command", required=True)
    show = commands.add_parser("show", help="print a profile as JSON (default: the paper's truck)")
    show.add_argument("source", nargs="?", default=PAPER_TRUCK.name, metavar="NAME|FILE")
    check = commands.add_parser("check", help="validate profile files, their register maps included")
    check.add_argument("sources", nargs="+", metavar="NAME|FILE")
    return parser


def summary(profile: VehicleProfile) -> str:
    limits = drive_limits(profile)
    mount = profile.nav200
    return (
        f"{profile.name}: wheelbase {profile.geometry.wheelbase:g} m, |v| ≤ {limits.v_max:g} m/s, "
        f"|δ| ≤ {limits.delta_max:g} rad, NAV200 at ({mount.x:g}, {mount.y:g}) m, {mount.heading:g} rad, "
        f"register map {'own' if profile.register_map is not None else 'default'}"
    )


def check(source: str) -> VehicleProfile:
    """The profile, its register map built (``ProfileError`` naming the file otherwise)."""
    profile = load_profile(source)
    try:
        map_for(profile)
    except RegisterMapError as error:
        raise ProfileError(f"{source}: register_map: {error}") from None
    return profile


def run(args: argparse.Namespace) -> int:
    if args.command == "show":
        try:
            profile = check(args.source)
        except ProfileError as error:
            print(f"forkfleet profile: {error}", file=sys.stderr)
            return 2
        print(json.dumps(profile.model_dump(mode="json"), indent=2, ensure_ascii=False))
        return 0
    failed = 0
    for source in args.sources:
        try:
            print(f"ok   {source}: {summary(check(source))}")
        except ProfileError as error:
            failed += 1
            print(f"FAIL {error}")
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
