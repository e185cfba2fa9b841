"""``forkfleet dispatcher``: the fleet's goal dispatcher (one per site).

Examples::

    forkfleet dispatcher
    forkfleet dispatcher --connect tcp/router:7447
    forkfleet dispatcher --site deploy/sites/warehouse.site.json

With ``--site``, goals go to the layout's nodes and stations and every truck drives under traffic control.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from services.common.profile import ProfileError, load_profile
from services.common.runtime import run_service, setup_logging
from services.common.site.layout import LayoutError, load_site
from services.common.zenoh_config import add_zenoh_arguments, settings_from_args
from services.dispatcher.service import DispatcherService
from services.dispatcher.site_desk import SiteDesk


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet dispatcher", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--site", type=Path, metavar="FILE", help="a site file naming its LIF layout")
    parser.add_argument(
        "--estop-keys",
        type=Path,
        metavar="FILE",
        help="keep the keys that release the e-stops it holds here (mode 0600), so that a restarted dispatcher "
        "holds those trucks again and can release them (default: in memory only)",
    )
    parser.add_argument("--log-level", default="INFO")
    add_zenoh_arguments(parser)
    return parser


def load_desk(path: Path) -> SiteDesk:
    """The site's traffic control (``LayoutError`` or ``ProfileError`` with what is wrong)."""
    site = load_site(path)
    source = site.file.profile
    if source is not None and Path(source).suffix and not Path(source).is_absolute():
        source = str(path.parent / source)
    return SiteDesk(site, load_profile(source))


def run(args: argparse.Namespace) -> int:
    setup_logging(args.log_level)
    desk = None
    if args.site is not None:
        try:
            desk = load_desk(args.site)
        except (LayoutError, ProfileError, ValueError) as error:
            print(f"forkfleet dispatcher: {error}", file=sys.stderr)
            return 2
    settings = settings_from_args(args, "dispatcher")
    keys = args.estop_keys
    return run_service(
        "dispatcher", "_", settings, lambda rt: DispatcherService(rt, desk=desk, estop_keys=keys).run(), announce=False
    )


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
