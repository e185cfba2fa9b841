"""``forkfleet bench fleet [--vehicles N]``: the most trucks this machine runs at 10 Hz with the pose → setpoint
p99 within 20 ms and no pose without its setpoint (the stack of ``tools.bench.latency``, N trucks at a time),
for each controller of ``--fleet-controllers``; at the first size, the pass-through stand-ins too (the floor
each controller's p50 is held against, same run).

Without ``--vehicles`` the sizes of ``--fleet-sizes`` are tried in order until one fails; with it, N alone.
Without ``--vehicles``, when no controller reaches the target, the pass-through floor is also driven at the target
size, in the same run: whether the simplest pipeline doing the same I/O could meet it at all.
Several trucks share each controller and plc process (``--per-process``; one Zenoh session and a thread per
truck), so 50 trucks are 5 + 5 service processes, a router, the bench and the emulated PLCs on one machine.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from tools.args import positive_float, positive_int
from tools.bench.report import BenchReport, Figure
from tools.bench.setpoints import percentile
from tools.bench.stack import Bench, Trucks

P99_LIMIT_MS = 20.0
TARGET = 100
OVER_FLOOR_LIMIT = 1.2
CONTROLLERS = ("hybrid", "robust")


def fleet_sizes(text: str) -> list[int]:
    """``10,20,30``: truck counts, each >= 1, in increasing order."""
    try:
        sizes = [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} must be truck counts separated by commas (10,20,30)") from None
    if any(size < 1 for size in sizes) or sizes != sorted(set(sizes)):
        raise argparse.ArgumentTypeError(f"{text!r}: truck counts must be >= 1 and increasing")
    return sizes


def controllers(text: str) -> tuple[str, ...]:
    """``hybrid,robust``: controllers the goals ask for, each once."""
    names = tuple(part.strip() for part in text.split(","))
    unknown = [name for name in names if name not in CONTROLLERS]
    if unknown or not names or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"{text!r} must name {' and/or '.join(CONTROLLERS)}, each once")
    return names


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--vehicles", type=positive_int, metavar="N", help="run N trucks only (default: try --fleet-sizes)"
    )
    parser.add_argument(
        "--fleet-sizes",
        type=fleet_sizes,
        default=fleet_sizes("10,20,30,40,50,60,70,100"),
        help="truck counts tried in order until one fails (default 10,20,...,70,100)",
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
        "--fleet-controllers",
        type=controllers,
        default=CONTROLLERS,
        help="the controllers each fleet size is driven with, in order (default hybrid,robust)",
    )
    parser.add_argument(
        "--fleet-floor",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="at the first size, also the pass-through stand-ins (tools.bench.passthrough), the floor (default on)",
    )
    parser.add_argument(
        "--fleet-tls",
        dest="tls",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="then the same sizes secured (mutual TLS, the ACL), the cost of access control (default on)",
    )


@dataclass
class FleetRun:
    """One fleet size driven: by whom, its latencies (s), and the CPU share of each role (1 core = 1.0)."""

    size: int
    who: str
    latencies: list[float] = field(default_factory=list)
    missing: int = 0
    untimed: int = 0
    cpu: dict[str, float] = field(default_factory=dict)
    error: str = ""

    @property
    def passed(self) -> bool:
        return not self.error and bool(self.latencies) and self.p(99) <= P99_LIMIT_MS and not self.missing

    def p(self, q: float) -> float:
        return percentile(self.latencies, q) * 1e3 if self.latencies else float("inf")

    def row(self) -> str:
        if self.error:
            return f"{self.who}, {self.size} trucks: {self.error}"
        total = len(self.latencies) + self.missing + self.untimed
        cpu = ", ".join(f"{name} {100 * value:.0f} %" for name, value in self.cpu.items())
        return (
            f"{self.who}, {self.size} trucks: p99 {self.p(99):.1f} ms, p50 {self.p(50):.2f} ms, "
            f"{self.missing}/{total} poses without a setpoint, {self.untimed} untimed (speed unchanged); "
            f"CPU (1 core = 100 %) {cpu}"
        )


def largest(
    sizes: list[int], args: argparse.Namespace, report: BenchReport, controller: str, secure: bool = False
) -> tuple[int, FleetRun]:
    """The largest of ``sizes`` (tried in order until one fails) that meets the limits, and the first size's run."""
    best, first = 0, None
    for size in sizes:
        run = drive_fleet(size, args, controller=controller, secure=secure)
        report.notes.append(("secured: " if secure else "") + run.row())
        first = first or run
        if not run.passed:
            break
        best = size
    assert first is not None, "fleet sizes are never empty"
    return best, first


def run(args: argparse.Namespace) -> BenchReport:
    report = BenchReport("fleet")
    sizes = [args.vehicles] if args.vehicles else args.fleet_sizes
    limits = f"p99 <= {P99_LIMIT_MS:g} ms, no loss"
    firsts: dict[str, FleetRun] = {}
    best: dict[str, int] = {}
    for controller in args.fleet_controllers:
        best[controller], firsts[controller] = largest(sizes, args, report, controller)
        name = "trucks_at_10hz" if controller == "hybrid" else f"trucks_at_10hz_{controller}"
        report.figures[name] = Figure(
            float(best[controller]), "trucks", target=f">= {TARGET} ({limits})", met=best[controller] >= TARGET
        )
    if args.fleet_floor:
        floor = drive_fleet(sizes[0], args, pass_through=True)
        report.notes.append(floor.row())
        for controller, first in firsts.items():
            if floor.latencies and first.latencies:
                value, base = first.p(50), floor.p(50)
                report.figures[f"{controller}_over_floor_p50"] = Figure(
                    value,
                    "ms",
                    baseline=f"pass-through floor p50, {sizes[0]} trucks, same run",
                    baseline_value=base,
                    target=f"ratio <= {OVER_FLOOR_LIMIT}",
                    met=value <= OVER_FLOOR_LIMIT * base,
                )
    if args.fleet_floor and not args.vehicles and max(best.values()) < TARGET:
        at_target = drive_fleet(TARGET, args, pass_through=True)
        report.notes.append(f"the floor at the target size: {at_target.row()}")
        report.figures["floor_p99_at_target"] = Figure(
            at_target.p(99) if at_target.latencies else None,
            "ms",
            target=f"<= {P99_LIMIT_MS:g} ms and no loss at {TARGET} trucks (else out of this machine's reach)",
            met=at_target.passed,
            why=at_target.error or None,
        )
    if args.tls:
        controller = args.fleet_controllers[0]
        secured, _ = largest(sizes, args, report, controller, secure=True)
        report.figures["trucks_at_10hz_secured"] = Figure(
            float(secured),
            "trucks",
            baseline=f"the same without TLS ({controller}), same run",
            baseline_value=float(best[controller]) or None,
            target="ratio >= 0.9",
            met=best[controller] > 0 and secured / best[controller] >= 0.9,
        )
    report.notes.append(
        f"{args.per_process} trucks per controller process and per plc process (one Zenoh session, a thread per "
        f"truck), plc loops at {args.plc_rate:g} Hz; poses published by the bench at 10 Hz per truck, PLCs "
        "emulated in a child process of the bench (one asyncio loop, one thread stepping them), all on this machine"
    )
    return report


def drive_fleet(
    size: int, args: argparse.Namespace, controller: str = "hybrid", secure: bool = False, pass_through: bool = False
) -> FleetRun:
    """One fleet size on a fresh stack (``secure``: mutual TLS and the ACL, a controller and a plc identity per
    group of trucks; ``pass_through``: the stand-ins, grouped alike)."""
    who = "pass-through" if pass_through else controller
    result = FleetRun(size, who)
    with tempfile.TemporaryDirectory() as tmp:
        names = tuple(f"bench-{i + 1}" for i in range(size))
        bench = Bench(Path(tmp), secure=secure, vehicles=names, per_process=args.per_process)
        try:
            trucks = Trucks(
                bench,
                size,
                args.per_process,
                args.plc_rate,
                stamps="server",
                pass_through=pass_through,
                controller=controller,
            )
            extra = {"emulated PLCs": trucks.emulators.pid}
            before, begin = bench.cpu_seconds(extra), time.monotonic()
            timings = trucks.drive(args.fleet_seconds)
            now = bench.cpu_seconds(extra)
            result.cpu = {k: (v - before[k]) / (time.monotonic() - begin) for k, v in now.items()}
            result.latencies, result.missing, result.untimed = timings.latencies, timings.missing, timings.untimed
            trucks.close()
        except RuntimeError as error:
            result.error = str(error)
        finally:
            bench.close()
    return result
