"""``forkfleet layout``: check a site's layout (LIF 1.0) before a truck moves on it, draw it, or write the reference
warehouse.

Examples::

    forkfleet layout check deploy/sites/warehouse.lif.json --site deploy/sites/warehouse.site.json
    forkfleet layout check my-site.lif.json --profile reach.json   # one vehicle type, no keep-outs
    forkfleet layout show deploy/sites/warehouse.lif.json --site deploy/sites/warehouse.site.json --out layout.png
    forkfleet layout reference --out deploy/sites                   # the reference warehouse's two files

``check`` prints every problem with the id at fault and exits 2 when there is an error (warnings alone: 0).
A truck's profile name is its LIF vehicle type: the site's ``profile``/``profiles`` say which, else ``--profile``
(default the paper's truck).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from schemas.vehicle import VehicleProfile
from services.common.profile import ProfileError, add_profile_argument, load_profile
from services.common.site.check import check_site
from services.common.site.layout import LayoutError, Site, load_layout
from services.common.site.resources import site_starts


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet layout", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    commands = parser.add_subparsers(dest="command", required=True)
    check = commands.add_parser("check", help="validate a LIF layout (and its site's keep-outs and starts)")
    show = commands.add_parser("show", help="draw a layout to a PNG")
    for sub in (check, show):
        sub.add_argument("layout", type=Path, metavar="FILE", help="the LIF 1.0 file")
        sub.add_argument("--site", type=Path, metavar="SITE", help="the site file naming it (keep-outs, trucks)")
        add_profile_argument(sub)
    show.add_argument("--out", type=Path, required=True, metavar="PNG", help="where to write the drawing")
    reference = commands.add_parser("reference", help="write forkfleet's reference warehouse (LIF and site file)")
    reference.add_argument("--out", type=Path, required=True, metavar="DIR")
    reference.add_argument("--vehicles", type=int, default=4, help="trucks in its site file (default 4)")
    return parser


def profiles_of(site: Site, fallback: str) -> dict[str, VehicleProfile]:
    """Vehicle type → profile for every truck the site names (its folder resolves relative paths)."""
    folder = site.path.parent if site.path is not None else Path.cwd()
    sources = {site.file.profile or fallback, *site.file.profiles.values()}
    out = {}
    for source in sources:
        path = Path(source)
        profile = load_profile(source if not path.suffix or path.is_absolute() else folder / path)
        out[profile.name] = profile
    return out


def run(args: argparse.Namespace) -> int:
    if args.command == "reference":
        return write_reference(args.out, args.vehicles)
    try:
        site = load_layout(args.layout, args.site)
        profiles = profiles_of(site, args.profile)
    except (LayoutError, ProfileError) as error:
        print(f"forkfleet layout: {error}", file=sys.stderr)
        return 2
    if args.command == "show":
        from tools.layout_plot import draw_site

        draw_site(site, profiles, args.out)
        print(f"wrote {args.out}")
        return 0
    try:
        starts = site_starts(site, profiles)
        problems = check_site(site, profiles, starts)
    except (LayoutError, ValueError) as error:
        print(f"forkfleet layout: {error}", file=sys.stderr)
        return 2
    for problem in problems:
        print(problem)
    errors = sum(p.severity == "error" for p in problems)
    layout = site.layout
    print(
        f"{args.layout}: layout {layout.layoutId!r}: {len(layout.nodes)} nodes, {len(layout.edges)} edges, "
        f"{len(layout.stations)} stations, {len(site.file.keep_out)} keep-outs; {errors} errors, "
        f"{len(problems) - errors} warnings"
    )
    return 2 if errors else 0


def write_reference(folder: Path, vehicles: int) -> int:
    from sim import warehouse

    if not 1 <= vehicles <= 100:
        print("forkfleet layout reference: --vehicles must be within 1–100", file=sys.stderr)
        return 2
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "warehouse.lif.json").write_text(json.dumps(warehouse.lif(), indent=1) + "\n")
    (folder / "warehouse.site.json").write_text(json.dumps(warehouse.site(vehicles=vehicles), indent=1) + "\n")
    print(f"wrote {folder / 'warehouse.lif.json'} and {folder / 'warehouse.site.json'}")
    return 0
