"""``forkfleet floor``: the fastest the truck can physically arrive, against T* and against a controller.

For a scenario's start poses (``--every K``: every K-th of them), it solves the time-optimal arrival
(``sim.time_optimal``: the kinematics, the drive's and the steering's limits, noise-free, open loop) and runs the
scenario's controller from the same starts (the batch simulator, NAV200 noise, motor model). It prints, overall
and by start distance, the floor over T*, the controller over T*, and the controller over the floor.

Examples::

    forkfleet floor --scenario close-range --every 5
    forkfleet floor --scenario ring --every 13 --jobs 2 --json floor-ring.json
    forkfleet floor --scenario paper-experiment --controller hybrid

Needs the ``floor`` extra (CasADi): ``pip install 'forkfleet[floor]'``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from sim.closed_loop import Pose, Scenario, simulate_batch
from sim.time_limit import time_limit
from tools.args import positive_int
from tools.montecarlo import DISTANCE_BANDS
from tools.simulate import add_scenario_arguments, scenario_from_args

NEVER = 1e300
"""The ratio a run that never arrived stands for while percentiles are taken (inf would interpolate to nan)."""


def _floor_of(job: tuple[Pose, Pose, Any, int]) -> tuple[float, int] | None:
    from sim.time_optimal import fastest_arrival

    start, goal, limits, intervals = job
    arrival = fastest_arrival(start, goal, limits, intervals)
    return None if arrival is None else (arrival.time, arrival.reverses)


def sample(scenario: Scenario, every: int) -> list[Pose]:
    starts = list(scenario.starts) if scenario.starts else [scenario.start]
    return starts[::every]


def measure(scenario: Scenario, starts: list[Pose], args: argparse.Namespace) -> list[dict[str, Any]]:
    """Per start: T*, the floor, the reversals it makes, and the controller's time to goal (None: not arrived)."""
    from sim.time_optimal import TruckLimits

    gains, motors = scenario.params.gains, scenario.motors
    limits = TruckLimits.for_motors(gains.l, gains.v_max, motors)
    jobs = [(start, scenario.goal, limits, args.intervals) for start in starts]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            floors = list(pool.map(_floor_of, jobs))
    else:
        floors = [_floor_of(job) for job in jobs]
    limit = time_limit(np.array(starts), scenario.goal, gains.l, gains.v_max, motors)
    runs = replace(scenario, starts=tuple(starts), start=starts[0])
    batch = simulate_batch(runs, len(starts), seed=args.seed)
    rows = []
    for i, start in enumerate(starts):
        reached = float(batch.metrics["time_to_goal"][i])
        found = floors[i]
        rows.append(
            {
                "start": list(start),
                "distance": round(float(np.hypot(start[0] - scenario.goal[0], start[1] - scenario.goal[1])), 3),
                "t_star": float(limit[i]),
                "floor": None if found is None else found[0],
                "floor_reversals": None if found is None else found[1],
                "controller": reached if np.isfinite(reached) else None,
            }
        )
    return rows


def _ratios(rows: list[dict[str, Any]], top: str, bottom: str) -> dict[str, float | int] | None:
    """median, p90 and worst of ``top`` over ``bottom`` where ``bottom`` exists; a run that never arrived counts
    as infinitely slow (so the worst, and the percentiles it reaches, are inf)."""
    pairs = [(r[top], r[bottom]) for r in rows if r[bottom] is not None and r[bottom] > 0]
    if not pairs:
        return None
    ratio = np.array([NEVER if t is None else t / b for t, b in pairs])

    def finite(value: float) -> float:
        return float("inf") if value >= NEVER / 2 else float(value)

    return {
        "starts": len(pairs),
        "not_arrived": sum(t is None for t, _ in pairs),
        "median": finite(float(np.median(ratio))),
        "p90": finite(float(np.percentile(ratio, 90))),
        "worst": finite(float(ratio.max())),
    }


def summarize(scenario: Scenario, rows: list[dict[str, Any]], every: int, wall: float) -> dict[str, Any]:
    comparisons = {"floor/t_star": ("floor", "t_star"), "controller/t_star": ("controller", "t_star")}
    comparisons["controller/floor"] = ("controller", "floor")
    bands: dict[str, Any] = {}
    for low, high in DISTANCE_BANDS:
        inside = [r for r in rows if (r["distance"] > low or low == 0.0) and r["distance"] <= high]
        if inside:
            name = f"{low:g}–{high:g} m" if np.isfinite(high) else f"> {low:g} m"
            bands[name] = {key: _ratios(inside, *pair) for key, pair in comparisons.items()}
    return {
        "scenario": scenario.name,
        "controller": scenario.params.controller,
        "every": every,
        "starts": len(rows),
        "floor_not_found": sum(r["floor"] is None for r in rows),
        "overall": {key: _ratios(rows, *pair) for key, pair in comparisons.items()},
        "by_distance": bands,
        "wall_time": wall,
        "rows": rows,
    }


def _text(r: dict[str, Any] | None) -> str:
    if r is None:
        return "none"
    missing = f", {r['not_arrived']} never arrived" if r["not_arrived"] else ""
    return f"median {r['median']:.2f}×, p90 {r['p90']:.2f}×, worst {r['worst']:.2f}× ({r['starts']}{missing})"


def format_summary(summary: dict[str, Any]) -> str:
    names = {
        "floor/t_star": "time-optimal floor over T*",
        "controller/t_star": f"{summary['controller']} over T*",
        "controller/floor": f"{summary['controller']} over the floor",
    }
    lines = [
        f"{summary['scenario']}: {summary['starts']} starts (every {summary['every']}), no floor found for "
        f"{summary['floor_not_found']}; {summary['wall_time']:.0f} s"
    ]
    lines += [f"  {names[key]}: {_text(value)}" for key, value in summary["overall"].items()]
    for band, values in summary["by_distance"].items():
        lines.append(f"  {band}: " + "; ".join(f"{names[k].split(' over ')[0]}/{k.split('/')[1]} {_text(v)}"
                                              for k, v in values.items()))  # fmt: skip
    return "\n".join(lines)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet floor", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_scenario_arguments(parser)
    parser.add_argument("--every", type=positive_int, default=1, metavar="K", help="every K-th start (default 1)")
    parser.add_argument("--intervals", type=positive_int, default=60, help="shooting intervals (default 60)")
    parser.add_argument("--jobs", type=positive_int, default=1, help="solver processes (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="the controller's noise seed")
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the summary and every start here")
    return parser


def run(args: argparse.Namespace) -> int:
    try:
        import casadi  # noqa: F401
    except ImportError:
        print("forkfleet floor: needs CasADi: pip install 'forkfleet[floor]'", file=sys.stderr)
        return 2
    if args.intervals < 4:
        print("forkfleet floor: --intervals must be at least 4", file=sys.stderr)
        return 2
    try:
        scenario = scenario_from_args(args)
    except ValueError as error:
        print(f"forkfleet floor: {error}", file=sys.stderr)
        return 2
    began = time.perf_counter()
    starts = sample(scenario, args.every)
    rows = measure(scenario, starts, args)
    summary = summarize(scenario, rows, args.every, time.perf_counter() - began)
    print(format_summary(summary))
    if args.json:
        args.json.write_text(json.dumps(summary, indent=2))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
