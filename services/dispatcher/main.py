"""``forkfleet dispatcher``: the fleet's goal dispatcher (one per site).

Examples::

    forkfleet dispatcher
    forkfleet dispatcher --connect tcp/router:7447
"""

from __future__ import annotations

import argparse

from services.common.runtime import run_service, setup_logging
from services.common.zenoh_config import add_zenoh_arguments, settings_from_args
from services.dispatcher.service import DispatcherService


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet dispatcher", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--log-level", default="INFO")
    add_zenoh_arguments(parser)
    return parser


def run(args: argparse.Namespace) -> int:
    setup_logging(args.log_level)
    settings = settings_from_args(args, "dispatcher")
    return run_service("dispatcher", "_", settings, lambda rt: DispatcherService(rt).run(), announce=False)


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
