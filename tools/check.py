"""``forkfleet check``: exit 0 when the given liveliness tokens are up (a container health check).

Examples::

    forkfleet check fleet/forklift-1/alive/plc
    forkfleet check 'fleet/*/alive/controller' --count 2
"""

from __future__ import annotations

import argparse
import sys

from services.common.zenoh_config import add_zenoh_arguments, settings_from_args


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet check", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("tokens", nargs="+", help="liveliness key expressions")
    parser.add_argument("--count", type=int, default=1, help="tokens each expression must match (default 1)")
    parser.add_argument("--timeout", type=float, default=2.0)
    add_zenoh_arguments(parser)
    return parser


def run(args: argparse.Namespace) -> int:
    import zenoh

    zenoh.init_log_from_env_or("error")
    try:
        config = settings_from_args(args, "viewer").build()
    except (ValueError, OSError) as error:
        print(f"forkfleet check: {error}", file=sys.stderr)
        return 2
    try:
        session = zenoh.open(config)
    except zenoh.ZError as error:
        print(f"forkfleet check: no router: {error}", file=sys.stderr)
        return 1
    missing = []
    with session:
        for expr in args.tokens:
            found = [r for r in session.liveliness().get(expr, timeout=args.timeout) if r.ok]
            if len(found) < args.count:
                missing.append(f"{expr} ({len(found)}/{args.count})")
    if missing:
        print(f"forkfleet check: not alive: {', '.join(missing)}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
