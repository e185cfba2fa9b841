"""``forkfleet record``: every topic of the fleet to MCAP.

Examples::

    forkfleet record --out recordings
    forkfleet record --out recordings --keys 'forklift-1/**' --split-size 100 --split-duration 600
    forkfleet record --out /var/lib/forkfleet/black-box --keys 'forklift-1/**' --prefix forklift-1 --keep-size 2000 \
        --vehicle forklift-1    # a truck's black box: its health and liveliness under the truck's keys
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from schemas.common import FLEET_WIDE
from schemas.keys import check_vehicle
from services.common.runtime import ServiceRuntime, setup_logging
from services.common.zenoh_config import add_zenoh_arguments, settings_from_args
from services.recorder.service import Recorder, RecorderConfig, RecorderStartError


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet record", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=Path("recordings"), help="folder for the .mcap files")
    parser.add_argument("--keys", default="**", help="key expression under the root (default **)")
    parser.add_argument("--split-size", type=float, default=512.0, metavar="MB", help="start a new file at MB")
    parser.add_argument("--split-duration", type=float, default=3600.0, metavar="S", help="new file every S s")
    parser.add_argument(
        "--prefix", default="fleet", help="parts are named PREFIX-<UTC start>.mcap (a black box: the truck's name)"
    )
    parser.add_argument(
        "--keep-size",
        type=float,
        metavar="MB",
        help="keep at most MB of this recorder's parts in --out: the oldest go when a new part starts",
    )
    parser.add_argument(
        "--vehicle",
        help="a truck's black box: health and liveliness under the truck's keys, and (with --tls) the identity "
        "blackbox/VEHICLE",
    )
    parser.add_argument("--log-level", default="INFO")
    add_zenoh_arguments(parser)
    return parser


def run(args: argparse.Namespace) -> int:
    setup_logging(args.log_level)
    if args.split_size <= 0 or args.split_duration <= 0:
        print("forkfleet record: --split-size and --split-duration must be > 0", file=sys.stderr)
        return 2
    try:
        if args.vehicle is not None:
            check_vehicle(args.vehicle)
        config = RecorderConfig(
            args.out,
            keys=args.keys,
            split_size=args.split_size,
            split_duration=args.split_duration,
            prefix=args.prefix,
            keep_size=args.keep_size,
        )
    except ValueError as error:
        print(f"forkfleet record: {error}", file=sys.stderr)
        return 2
    # The liveliness token only once the subscription exists (the service's run() announces): whoever waits for
    # "recorder alive" loses nothing published after it.
    vehicle = args.vehicle or FLEET_WIDE
    identity = f"blackbox/{args.vehicle}" if args.vehicle else "recorder"
    with ServiceRuntime("recorder", vehicle, settings_from_args(args, identity), announce=False) as runtime:
        runtime.install_signal_handlers()
        recorder = Recorder(config, runtime)
        try:
            recorder.run()
        except RecorderStartError as error:
            print(f"forkfleet record: {error.strerror}", file=sys.stderr, flush=True)
            return 1
        print(f"recorded {len(recorder.files)} file(s): {', '.join(str(p) for p in recorder.files)}", flush=True)
        if recorder.dropped:
            print(f"forkfleet record: {recorder.dropped} messages dropped during disk faults", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
