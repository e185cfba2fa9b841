"""``forkfleet bench traffic``: traffic control on a site, in the fast simulation (the dispatcher's scheduler, the
controller's follower and arrival, the plant and motors, in simulated time) over random station-to-station
tasks, several seeds and fleet sizes, against the **ghost bound** measured in the same run: the same trucks and
task streams with traffic control off and bodies passing through each other.

Examples::

    forkfleet bench traffic
    forkfleet bench traffic --traffic-sizes 2,4,8,16,32 --traffic-seeds 8 --traffic-duration 3600
    forkfleet bench traffic --site my.site.json --traffic-sizes 4,8
    forkfleet bench traffic --traffic-stack      # and the real stack: 4 trucks, 3 minutes, through the CLI

Figures: collisions and the least distance between footprints, protective-field stops per 1000 tasks (traffic
control, not the field, keeps trucks apart), deadlocks (a truck with a task unmoved for 60 s), throughput against
the ghost at each size, the grant decision's p99 at the largest size.
"""

from __future__ import annotations

import argparse
import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from services.common.site.layout import load_site
from tools.args import positive_float, positive_int
from tools.bench.report import BenchReport, Figure

REFERENCE = Path(__file__).resolve().parents[2] / "deploy" / "sites" / "warehouse.site.json"
TARGET_RATIO = {8: 0.85, 16: 0.7}
"""Throughput against the ghost the issue asks for, by fleet size."""
DECISION_P99 = 0.002
TASKS_WANTED = 10_000


def sizes(text: str) -> tuple[int, ...]:
    try:
        out = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: fleet sizes are integers, comma-separated") from None
    if not out or any(not 1 <= n <= 100 for n in out):
        raise argparse.ArgumentTypeError(f"{text!r}: fleet sizes within 1–100")
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--site", type=Path, default=REFERENCE, help="site file (default: the reference warehouse)")
    parser.add_argument("--traffic-sizes", type=sizes, default=sizes("2,4,8,16,32"), help="fleet sizes")
    parser.add_argument("--traffic-seeds", type=positive_int, default=2, help="task streams per size (default 2)")
    parser.add_argument(
        "--traffic-duration", type=positive_float, default=1800.0, help="simulated s per run (default 1800)"
    )
    parser.add_argument("--traffic-jobs", type=positive_int, default=os.cpu_count() or 1, help="processes in parallel")
    parser.add_argument(
        "--traffic-stack", action="store_true", help="also run the real stack: 4 trucks, 3 minutes, through the CLI"
    )


@dataclass(frozen=True)
class Run:
    site: str
    trucks: int
    seed: int
    duration: float
    traffic: bool


def run_one(run: Run) -> dict[str, Any]:
    """One fast simulation (in a worker process)."""
    from sim.traffic_sim import FloorConfig, run_floor

    site = load_site(Path(run.site))
    result = run_floor(FloorConfig(site, trucks=run.trucks, seed=run.seed, duration=run.duration, traffic=run.traffic))
    return {
        "trucks": run.trucks,
        "seed": run.seed,
        "traffic": run.traffic,
        "tasks": result.tasks,
        "collisions": len(result.collisions),
        "field_stops": result.field_stops,
        "least_distance": result.least_distance,
        "deadlocks": result.deadlocks,
        "longest_unmoved": result.longest_unmoved,
        "decisions": result.decisions,
        "counters": result.counters,
        "wall": result.wall_time,
    }


def run(args: argparse.Namespace) -> BenchReport:
    site = load_site(args.site)
    clearance = site.traffic.clearance
    runs = [
        Run(str(args.site), n, seed, args.traffic_duration, traffic)
        for n in args.traffic_sizes
        for seed in range(args.traffic_seeds)
        for traffic in (True, False)
    ]
    runs.sort(key=lambda r: -r.trucks)  # the longest first: the pool ends together
    with ProcessPoolExecutor(max_workers=args.traffic_jobs) as pool:
        results = list(pool.map(run_one, runs))
    report = BenchReport("traffic")
    report.notes.append(
        f"site {args.site.name}: {args.traffic_seeds} seeds × {args.traffic_duration:g} s simulated per fleet size"
    )
    controlled = [r for r in results if r["traffic"]]
    tasks = sum(r["tasks"] for r in controlled)
    collisions = sum(r["collisions"] for r in controlled)
    field_stops = sum(r["field_stops"] for r in controlled)
    deadlocks = sum(r["deadlocks"] for r in controlled)
    least = min((r["least_distance"] for r in controlled), default=math.inf)
    report.figures["tasks"] = Figure(float(tasks), "tasks", target=f"≥ {TASKS_WANTED}", met=tasks >= TASKS_WANTED)
    report.figures["collisions"] = Figure(float(collisions), "contacts", target="0", met=collisions == 0)
    report.figures["least_distance"] = Figure(
        least if math.isfinite(least) else None, "m", target=f"≥ {clearance} (the clearance)", met=least >= clearance,
        why=None if math.isfinite(least) else "fewer than two trucks",
    )  # fmt: skip
    per_1000 = 1000.0 * field_stops / tasks if tasks else None
    report.figures["field_stops_per_1000_tasks"] = Figure(
        per_1000, "per 1000 tasks", target="≤ 1", met=per_1000 is not None and per_1000 <= 1.0,
        why=None if tasks else "no task done",
    )  # fmt: skip
    report.figures["deadlocks"] = Figure(float(deadlocks), "trucks unmoved 60 s with a task", target="0",
                                         met=deadlocks == 0)  # fmt: skip
    for n in args.traffic_sizes:
        mine = sum(r["tasks"] for r in controlled if r["trucks"] == n)
        ghost = sum(r["tasks"] for r in results if not r["traffic"] and r["trucks"] == n)
        hours = args.traffic_seeds * args.traffic_duration / 3600.0
        target = TARGET_RATIO.get(n)
        ratio = mine / ghost if ghost else None
        report.figures[f"throughput_{n}_trucks"] = Figure(
            mine / hours, "tasks/h", baseline="ghost (no traffic control, bodies pass through)",
            baseline_value=ghost / hours if ghost else None,
            target=f"≥ {target}× the ghost" if target else None,
            met=None if target is None or ratio is None else ratio >= target,
        )  # fmt: skip
    largest = max(args.traffic_sizes)
    decisions = [d for r in controlled if r["trucks"] == largest for d in r["decisions"]]
    p99 = float(np.percentile(decisions, 99)) if decisions else None
    report.figures[f"decision_p99_{largest}_trucks"] = Figure(
        p99 * 1e3 if p99 is not None else None, "ms", target=f"≤ {DECISION_P99 * 1e3:g} ms" if largest >= 32 else None,
        met=None if p99 is None or largest < 32 else p99 <= DECISION_P99, why=None if decisions else "no decision",
    )  # fmt: skip
    counters: dict[str, int] = {}
    for r in controlled:
        for k, v in r["counters"].items():
            counters[k] = counters.get(k, 0) + v
    report.notes.append("traffic control's counters: " + ", ".join(f"{k} {v}" for k, v in sorted(counters.items())))
    report.notes.append(
        "longest a truck with a task stood (s), by size: "
        + ", ".join(
            f"{n}: {max(r['longest_unmoved'] for r in controlled if r['trucks'] == n):.0f}" for n in args.traffic_sizes
        )
    )
    wall = sum(r["wall"] for r in results)
    report.notes.append(f"{len(results)} runs, {wall:.0f} s of processor time")
    if args.traffic_stack:
        from tools.bench.traffic_stack import stack_figures

        stack_figures(args, report)
    return report
