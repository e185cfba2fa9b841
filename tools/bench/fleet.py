"""``forkfleet bench fleet [--vehicles N]``: the most trucks this machine runs at 10 Hz with the pose → setpoint
p99 within 20 ms and no pose without its setpoint (the stack of ``tools.bench.latency``, N trucks at a time).

Without ``--vehicles`` the sizes of ``--fleet-sizes`` are tried in order until one fails; with it, N alone.
Several trucks share each controller and plc process (``--per-process``; one Zenoh session and a thread per
truck), so 50 trucks are 5 + 5 service processes, a router, the bench and the emulated PLCs on one machine.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from tools.args import positive_float, positive_int
from tools.bench.latency import Bench, Trucks, percentile
from tools.bench.report import BenchReport, Figure

P99_LIMIT_MS = 20.0
TARGET = 50


def fleet_sizes(text: str) -> list[int]:
    """``10,20,30``: truck counts, each >= 1, in increasing order."""
    try:
        sizes = [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} must be truck counts separated by commas (10,20,30)") from None
    if any(size < 1 for size in sizes) or sizes != sorted(set(sizes)):
        raise argparse.ArgumentTypeError(f"{text!r}: truck counts must be >= 1 and increasing")
    return sizes


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--vehicles", type=positive_int, metavar="N", help="run N trucks only (default: try --fleet-sizes)"
    )
    parser.add_argument(
        "--fleet-sizes",
        type=fleet_sizes,
        default=fleet_sizes("10,20,30,40,50,60,70"),
        help="truck counts tried in order until one fails (default 10,20,...,70)",
    )
    parser.add_argument("--fleet-seconds", type=positive_float, default=8.0, help="timed drive per size (default 8)")
    parser.add_argument(
        "--per-process",
        type=positive_int,
        default=10,
        help="trucks served by each controller and each plc process (default 10)",
    )
    parser.add_argument("--plc-rate", type=positive_float, default=10.0, help="plc loop rate (default 10 Hz)")
    parser.add_argument(
        "--fleet-tls",
        dest="tls",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="then the same sizes secured (mutual TLS, the ACL), the cost of access control (default on)",
    )


def largest(sizes: list[int], args: argparse.Namespace, secure: bool, report: BenchReport) -> int:
    """The largest of ``sizes`` (tried in order until one fails) that meets the limits."""
    best = 0
    for size in sizes:
        row, passed = _drive_fleet(size, args, secure)
        report.notes.append(("secured: " if secure else "") + row)
        if not passed:
            break
        best = size
    return best


def run(args: argparse.Namespace) -> BenchReport:
    report = BenchReport("fleet")
    sizes = [args.vehicles] if args.vehicles else args.fleet_sizes
    best = largest(sizes, args, False, report)
    report.figures["trucks_at_10hz"] = Figure(
        float(best), "trucks", target=f">= {TARGET} (p99 <= {P99_LIMIT_MS:g} ms, no loss)", met=best >= TARGET
    )
    if args.tls:
        secured = largest(sizes, args, True, report)
        report.figures["trucks_at_10hz_secured"] = Figure(
            float(secured),
            "trucks",
            baseline="the same without TLS, same run",
            baseline_value=float(best) or None,
            target="ratio >= 0.9",
            met=best > 0 and secured / best >= 0.9,
        )
    report.notes.append(
        f"{args.per_process} trucks per controller process and per plc process (one Zenoh session, a thread per "
        f"truck), plc loops at {args.plc_rate:g} Hz; poses published by the bench at 10 Hz per truck, PLCs "
        "emulated in a child process of the bench (one asyncio loop, one thread stepping them), all on this machine"
    )
    return report


def _drive_fleet(size: int, args: argparse.Namespace, secure: bool = False) -> tuple[str, bool]:
    """One fleet size on a fresh stack (``secure``: mutual TLS and the ACL, a controller and a plc identity per
    group of trucks): its report line, and whether it met the p99 and loss limits."""
    with tempfile.TemporaryDirectory() as tmp:
        names = tuple(f"bench-{i + 1}" for i in range(size))
        bench = Bench(Path(tmp), secure=secure, vehicles=names, per_process=args.per_process)
        try:
            trucks = Trucks(bench, size, args.per_process, args.plc_rate, stamps="server")
            extra = {"emulated PLCs": trucks.emulators.pid}
            before, begin = bench.cpu_seconds(extra), time.monotonic()
            latencies, total, missing = trucks.drive(args.fleet_seconds)
            now = bench.cpu_seconds(extra)
            share = {k: (v - before[k]) / (time.monotonic() - begin) for k, v in now.items()}
            trucks.close()
        except RuntimeError as error:
            return f"{size} trucks: {error}", False
        finally:
            bench.close()
    p99 = percentile(latencies, 99) * 1e3 if latencies else float("inf")
    cpu = ", ".join(f"{name} {100 * value:.0f} %" for name, value in share.items())
    row = f"{size} trucks: p99 {p99:.1f} ms, {missing}/{total} poses without a setpoint; CPU (1 core = 100 %) {cpu}"
    return row, p99 <= P99_LIMIT_MS and not missing
