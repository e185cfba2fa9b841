"""``forkfleet dispatcher``: the fleet's goal dispatcher (one per site).

Examples::

    forkfleet dispatcher
    forkfleet dispatcher --connect tcp/router:7447
"""

from __future__ import annotations

import argparse
import logging

from services.common.runtime import ServiceRuntime
from services.common.zenoh_config import add_zenoh_arguments, settings_from_args
from services.dispatcher.service import DispatcherService


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet dispatcher", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--log-level", default="INFO")
    add_zenoh_arguments(parser, ("--zenoh-config", "--config"))
    return parser


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    with ServiceRuntime("dispatcher", "_", settings_from_args(args)) as runtime:
        runtime.install_signal_handlers()
        DispatcherService(runtime).run()
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
