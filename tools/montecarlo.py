"""``forkfleet montecarlo``: many runs of a scenario at once, vectorised with numpy.

Examples::

    forkfleet montecarlo --scenario paper-experiment --runs 10000 --seed 1
    forkfleet montecarlo --scenario ring --controller global --json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from sim.closed_loop import BatchResult, simulate_batch
from tools.args import positive_int
from tools.simulate import add_scenario_arguments, scenario_from_args

PERCENTILES = (50, 90, 99, 100)


def _percentiles(values: np.ndarray) -> dict[str, float] | None:
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None
    return {f"p{p}": float(np.percentile(values, p)) for p in PERCENTILES}


def summarize(batch: BatchResult, wall_time: float) -> dict[str, Any]:
    """Success rate, error and time-to-goal percentiles, failure classes and throughput of a batch."""
    m = batch.metrics
    s = batch.scenario
    tol_p, tol_h = s.tolerance
    converged = m["converged"].astype(bool)
    position_ok = m["error_position"] <= tol_p
    heading_ok = m["error_orientation"] <= tol_h
    vehicle_steps = batch.runs * s.steps
    return {
        "scenario": s.name,
        "controller": s.params.controller,
        "runs": batch.runs,
        "seed": batch.seed,
        "tolerance": {"position": tol_p, "orientation": tol_h},
        "success_rate": float(converged.mean()),
        "failures": {
            "position_and_heading": int((~position_ok & ~heading_ok).sum()),
            "position_only": int((~position_ok & heading_ok).sum()),
            "heading_only": int((position_ok & ~heading_ok).sum()),
        },
        "error_position": _percentiles(m["error_position"]),
        "error_orientation": _percentiles(m["error_orientation"]),
        "time_to_goal": _percentiles(m["time_to_goal"]),
        "steering_variation_tail": _percentiles(m["steering_variation_tail"]),
        "wall_time": wall_time,
        "vehicle_steps": vehicle_steps,
        "vehicle_steps_per_second": vehicle_steps / wall_time if wall_time > 0 else None,
    }


def run_batch(batch_args: argparse.Namespace) -> tuple[BatchResult, dict[str, Any]]:
    s = scenario_from_args(batch_args)
    runs = batch_args.runs or (len(s.starts) if s.starts else 1000)
    started = time.perf_counter()
    batch = simulate_batch(s, runs, seed=batch_args.seed)
    return batch, summarize(batch, time.perf_counter() - started)


def format_summary(summary: dict[str, Any]) -> str:
    def pct(name: str, unit: str) -> str:
        values = summary[name]
        if values is None:
            return f"  {name}: none"
        return f"  {name} [{unit}]: " + ", ".join(f"{k} {v:.4g}" for k, v in values.items())

    tol = summary["tolerance"]
    lines = [
        f"{summary['scenario']} ({summary['controller']}): {summary['runs']} runs, seed {summary['seed']}",
        f"  success {100 * summary['success_rate']:.1f} % (within {tol['position']} m and {tol['orientation']} rad)"
        f"; failures {summary['failures']}",
        pct("error_position", "m"),
        pct("error_orientation", "rad"),
        pct("time_to_goal", "s"),
        f"  wall time {summary['wall_time']:.2f} s, "
        f"{summary['vehicle_steps_per_second']:.3g} vehicle-steps/s (one step = one 100 ms control sample)",
    ]
    return "\n".join(lines)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet montecarlo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_scenario_arguments(parser)
    parser.add_argument("--runs", type=positive_int, help="number of runs (ring: one per start pose)")
    parser.add_argument("--seed", type=int, default=0, help="batch seed; run i uses noise seed (SEED, i)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def run(args: argparse.Namespace) -> int:
    try:
        _, summary = run_batch(args)
    except ValueError as error:
        print(f"forkfleet montecarlo: {error}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
