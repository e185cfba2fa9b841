"""``forkfleet bench NAME|all``: benchmarks that print a table and write ``bench-results/NAME.json``.

Examples::

    forkfleet bench sim
    forkfleet bench all --out bench-results
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

BENCHMARKS = ("sim", "step", "nav200", "plc", "record", "replay", "latency", "fleet", "up", "faults", "lab", "vda5050",
              "traffic", "idle")  # fmt: skip


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("name", choices=(*BENCHMARKS, "all"), help="benchmark to run")
    parser.add_argument("--out", type=Path, default=Path("bench-results"), help="folder for the JSON results")
    for name in BENCHMARKS:
        module = importlib.import_module(f"tools.bench.{name}")
        group = parser.add_argument_group(f"bench {name}")
        module.add_arguments(group)
    return parser


def run(args: argparse.Namespace) -> int:
    names = BENCHMARKS if args.name == "all" else (args.name,)
    failed = False
    for name in names:
        module = importlib.import_module(f"tools.bench.{name}")
        report = module.run(args)
        path = report.write(args.out)
        print(report.table())
        print(f"   written: {path}")
        failed = failed or any(f.met is False for f in report.figures.values())
    return 0 if not failed else 1


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
