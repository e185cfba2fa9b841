"""``forkfleet montecarlo``: many runs of a scenario at once, vectorised with numpy.

Examples::

    forkfleet montecarlo --scenario paper-experiment --runs 10000 --seed 1
    forkfleet montecarlo --scenario ring --controller robust --runs 2592   # 864 starts x 3 noise seeds
    forkfleet montecarlo --scenario ring --controller global --json

Time to goal is compared with a budget per run: 1.5 x the straight-line distance at the speed limit plus a
turning allowance (``--turn-allowance``, default 15 s: up to 2 pi of heading change at full lock and the
truck's top speed, 0.83 rad/s, 7.6 s; four lock-to-lock wheel swings at 1.2 rad/s, 4.9 s; the final 0.1 m
and the stop, 2.5 s).

It is also compared with the physical limit T* (``sim.time_limit``: the bang–bang time over the drive wheel's
shortest path, steering slew and reversals left out): the ratio of each run's time to goal to its T*, overall
and by start distance.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from sim.closed_loop import BatchResult, simulate_batch
from sim.time_limit import time_limit
from tools.args import non_negative_float, positive_int
from tools.simulate import add_scenario_arguments, scenario_from_args

PERCENTILES = (50, 90, 99, 100)
TURN_ALLOWANCE = 15.0
"""s; see the module docstring."""
DISTANCE_BANDS = ((0.0, 0.6), (0.6, 2.0), (2.0, 4.0), (4.0, float("inf")))
"""m: start distances the ratio to T* is also given by, each band up to and including its upper end (the first:
a truck re-docking close to its goal)."""
REST_STEERING = 0.01
"""rad over the last 10 s: at rest, the steering varies by no more than this."""


def _percentiles(values: np.ndarray) -> dict[str, float] | None:
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None
    return {f"p{p}": float(np.percentile(values, p)) for p in PERCENTILES}


def _ratio_summary(ratio: np.ndarray) -> dict[str, float | int] | None:
    done = ratio[np.isfinite(ratio)]
    if done.size == 0:
        return None
    return {
        "runs": int(ratio.size),
        "median": float(np.median(done)),
        "p90": float(np.percentile(done, 90)),
        "worst": float(done.max()) if done.size == ratio.size else float("inf"),
    }


def limit_ratios(batch: BatchResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per run: T* (s), time to goal over T* (inf for a run that never arrived) and start distance (m, to the mm)."""
    s = batch.scenario
    limit = time_limit(batch.starts, s.goal, s.params.gains.l, s.params.gains.v_max, s.motors)
    ttg = batch.metrics["time_to_goal"]
    ratio = np.where(limit > 0, ttg / np.where(limit > 0, limit, 1.0), np.nan)
    ratio = np.where(np.isfinite(ttg), ratio, np.inf)
    distance = np.round(np.hypot(batch.starts[:, 0] - s.goal[0], batch.starts[:, 1] - s.goal[1]), 3)
    return limit, ratio, distance


def time_to_limit(batch: BatchResult) -> dict[str, Any]:
    """Each run's time to goal over its T*: median, p90 and worst (inf when a run never arrived), by distance."""
    limit, ratio, distance = limit_ratios(batch)
    bands = {}
    for low, high in DISTANCE_BANDS:  # each band holds its upper end (to the mm): a 0.6 m start is close range
        inside = ((distance > low) | (low == 0.0)) & (distance <= high)
        if inside.any():
            bands[f"{low:g}–{high:g} m" if np.isfinite(high) else f"> {low:g} m"] = _ratio_summary(ratio[inside])
    return {"t_star_p50": float(np.median(limit)), "ratio": _ratio_summary(ratio), "by_distance": bands}


def summarize(batch: BatchResult, wall_time: float, turn_allowance: float = TURN_ALLOWANCE) -> dict[str, Any]:
    """Success rate, error and time-to-goal percentiles, failure classes, rest, time budget and throughput."""
    m = batch.metrics
    s = batch.scenario
    distance = np.hypot(batch.starts[:, 0] - s.goal[0], batch.starts[:, 1] - s.goal[1])
    straight = distance / s.params.gains.v_max
    budget = 1.5 * straight + turn_allowance
    ttg = m["time_to_goal"]
    done = np.isfinite(ttg)
    at_rest = (
        m["converged"].astype(bool) & (m["speed_tail_max"] == 0.0) & (m["steering_variation_tail"] <= REST_STEERING)
    )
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
        "at_rest": {
            "share": float(at_rest.mean()),
            "definition": f"at the goal, commanded speed exactly 0 and Σ|Δδ| ≤ {REST_STEERING} rad over the last "
            f"{s.tail_window:g} s",
        },
        "time_budget": {
            "turn_allowance": turn_allowance,
            "straight_line_p50": float(np.median(straight)),
            "budget_p50": float(np.median(budget)),
            "time_to_goal_p50": float(np.median(ttg[done])) if done.any() else None,
            "within_budget": float(np.mean(done & (np.nan_to_num(ttg, nan=np.inf) <= budget))),
            "longest": float(np.max(ttg[done])) if done.any() else None,
            "within_budget_by_distance": {
                f"{d:g}": float(np.mean(done[sel] & (np.nan_to_num(ttg[sel], nan=np.inf) <= budget[sel])))
                for d in np.unique(np.round(distance, 3))
                if (sel := np.isclose(np.round(distance, 3), d)).sum() >= 10
            },
        },
        "time_to_limit": time_to_limit(batch),
        "wall_time": wall_time,
        "vehicle_steps": vehicle_steps,
        "vehicle_steps_per_second": vehicle_steps / wall_time if wall_time > 0 else None,
    }


def run_batch(batch_args: argparse.Namespace) -> tuple[BatchResult, dict[str, Any]]:
    s = scenario_from_args(batch_args)
    runs = batch_args.runs or (len(s.starts) if s.starts else 1000)
    started = time.perf_counter()
    batch = simulate_batch(s, runs, seed=batch_args.seed)
    allowance = getattr(batch_args, "turn_allowance", TURN_ALLOWANCE)
    return batch, summarize(batch, time.perf_counter() - started, allowance)


def _num(value: float | None) -> str:
    return "—" if value is None else f"{value:.1f}"


def _limit_line(limit: dict[str, Any]) -> str:
    def text(r: dict[str, float] | None) -> str:
        if r is None:
            return "none arrived"
        return f"median {r['median']:.2f}×, p90 {r['p90']:.2f}×, worst {r['worst']:.2f}×"

    line = f"  time to goal over the physical limit T* (median T* {limit['t_star_p50']:.1f} s): {text(limit['ratio'])}"
    bands = "; ".join(f"{band} ({r['runs'] if r else 0}): {text(r)}" for band, r in limit["by_distance"].items())
    return f"{line}\n    by start distance: {bands}" if bands else line


def format_summary(summary: dict[str, Any]) -> str:
    def pct(name: str, unit: str) -> str:
        values = summary[name]
        if values is None:
            return f"  {name}: none"
        return f"  {name} [{unit}]: " + ", ".join(f"{k} {v:.4g}" for k, v in values.items())

    tol = summary["tolerance"]
    tb = summary["time_budget"]
    lines = [
        f"{summary['scenario']} ({summary['controller']}): {summary['runs']} runs, seed {summary['seed']}",
        f"  success {100 * summary['success_rate']:.1f} % (within {tol['position']} m and {tol['orientation']} rad)"
        f"; failures {summary['failures']}",
        pct("error_position", "m"),
        pct("error_orientation", "rad"),
        pct("time_to_goal", "s"),
        f"  at rest {100 * summary['at_rest']['share']:.1f} % ({summary['at_rest']['definition']})",
        f"  time budget (1.5 x straight line at the speed limit + {tb['turn_allowance']:g} s turning): median "
        f"time to goal {_num(tb['time_to_goal_p50'])} s against a median budget of {tb['budget_p50']:.1f} s; "
        f"{100 * tb['within_budget']:.1f} % of runs within their budget; longest {_num(tb['longest'])} s",
        _limit_line(summary["time_to_limit"]),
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
    parser.add_argument(
        "--turn-allowance",
        type=non_negative_float,
        default=TURN_ALLOWANCE,
        metavar="S",
        help=f"time-to-goal budget: 1.5 x straight line at the speed limit + this (default {TURN_ALLOWANCE:g} s)",
    )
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
