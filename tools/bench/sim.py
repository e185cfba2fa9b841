"""``forkfleet bench sim``: the vectorised batch against a loop of single runs, in vehicle-steps per second.

A vehicle-step is one 100 ms control sample of one truck, with its ten 10 ms plant and motor steps.
"""

from __future__ import annotations

import argparse
import time

from sim.closed_loop import BATCH_CHUNK, simulate, simulate_batch
from sim.scenarios import scenario
from tools.args import positive_int
from tools.bench.report import BenchReport, Figure


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--single-runs", type=positive_int, default=5, help="runs in the single-run loop")
    parser.add_argument(
        "--batch-runs", type=positive_int, default=10_000, help="runs in the batch (default 10000, a Monte Carlo's)"
    )
    parser.add_argument("--montecarlo-runs", type=positive_int, default=10_000, help="runs of the full Monte Carlo")


def run(args: argparse.Namespace) -> BenchReport:
    s = scenario("paper-experiment")
    report = BenchReport("sim")
    started = time.perf_counter()
    for i in range(args.single_runs):
        simulate(s, seed=0, index=i)
    single_rate = args.single_runs * s.steps / (time.perf_counter() - started)
    started = time.perf_counter()
    simulate_batch(s, args.batch_runs, seed=0)
    batch_rate = args.batch_runs * s.steps / (time.perf_counter() - started)
    report.figures["batch_throughput"] = Figure(
        batch_rate,
        "vehicle-steps/s",
        baseline=f"loop of {args.single_runs} single runs",
        baseline_value=single_rate,
        target="ratio >= 100",
        met=batch_rate / single_rate >= 100,
    )
    started = time.perf_counter()
    batch = simulate_batch(s, args.montecarlo_runs, seed=1)
    elapsed = time.perf_counter() - started
    report.figures["montecarlo_time"] = Figure(
        elapsed,
        "s",
        target=f"{args.montecarlo_runs} runs of paper-experiment finish",
        met=True,
    )
    success = float(batch.metrics["converged"].mean())
    report.figures["montecarlo_success"] = Figure(success, "share", target="(reported, not a target)")
    report.notes.append(
        f"scenario paper-experiment, {s.steps} control steps per run, batch chunks of {BATCH_CHUNK} runs; a single "
        "run is the float (math) path, the batch the numpy one"
    )
    return report
