"""``forkfleet bench step``: one control sample of each controller on one truck (the float path the controller
service runs), warm (back to back) and cold (after the ~100 ms a service sleeps between poses), against the
paper's hybrid law measured in the same run.

The poses are a recorded approach (a simulated robust run on the experiment scenario), so each controller's
memory evolves as it would on a truck. Beside them, the robust step's floor: its evaluations of the navigation
variables alone, timed the same way, which no restructuring of the code removes.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace
from typing import Any

from services.controller.command import Goal2D
from services.controller.controllers import CONTROLLERS
from services.controller.law import navigation
from services.controller.modes import ControllerKind
from sim.closed_loop import simulate
from sim.scenarios import scenario
from tools.args import positive_int
from tools.bench.report import BenchReport, Figure

Sample = tuple[tuple[float, float, float], tuple[float, float]]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--step-samples", type=positive_int, default=30, help="cold samples per controller")
    parser.add_argument("--step-pause", type=float, default=0.1, help="s asleep before a cold sample")


def approach() -> list[Sample]:
    """Measured poses and odometry of a robust run from the experiment's start (ring tolerances)."""
    base = scenario("paper-experiment")
    run = simulate(replace(base, params=replace(base.params, controller=ControllerKind.ROBUST)), seed=0)
    t = run.trajectory
    return [
        ((float(t["x_meas"][k]), float(t["y_meas"][k]), float(t["theta_meas"][k])),
         (float(t["v_wheel"][k]), float(t["delta_wheel"][k])))
        for k in range(len(t["t"]))
    ]  # fmt: skip


def step_times(kind: ControllerKind, samples: list[Sample], pause: float, cold_samples: int) -> tuple[float, float]:
    """Median µs of one step, warm (every sample back to back) and cold (after ``pause`` s asleep)."""
    base = scenario("paper-experiment")
    params = replace(base.params, controller=kind)
    law = CONTROLLERS[kind]
    goal = Goal2D(*base.goal, tolerance=base.tolerance)
    state: Any = law.initial_state(())
    warm = []
    for pose, odometry in samples:
        begin = time.perf_counter()
        state, _ = law.step(state, pose, goal, params, base.control_period, odometry)
        warm.append(time.perf_counter() - begin)
    state = law.initial_state(())
    cold = []
    for pose, odometry in samples[:cold_samples]:
        time.sleep(pause)
        begin = time.perf_counter()
        state, _ = law.step(state, pose, goal, params, base.control_period, odometry)
        cold.append(time.perf_counter() - begin)
    return statistics.median(warm) * 1e6, statistics.median(cold) * 1e6


ROBUST_NAVIGATIONS = 6
"""How many times one robust sample evaluates the navigation variables (4)–(6): forward and reversed for the
direction, in the frame of travel, to the goal, to the corridor's goal and to the carrot."""


def geometry_times(samples: list[Sample], pause: float, cold_samples: int) -> tuple[float, float]:
    """The robust step's floor: its ``ROBUST_NAVIGATIONS`` evaluations of the navigation variables and nothing
    else (median µs, warm and cold as ``step_times``). No change of code shape removes them without changing
    what the controller computes."""
    goal = scenario("paper-experiment").goal

    def geometry(pose: tuple[float, float, float]) -> None:
        for _ in range(ROBUST_NAVIGATIONS):
            navigation(*pose, *goal)

    warm = []
    for pose, _ in samples:
        begin = time.perf_counter()
        geometry(pose)
        warm.append(time.perf_counter() - begin)
    cold = []
    for pose, _ in samples[:cold_samples]:
        time.sleep(pause)
        begin = time.perf_counter()
        geometry(pose)
        cold.append(time.perf_counter() - begin)
    return statistics.median(warm) * 1e6, statistics.median(cold) * 1e6


def run(args: argparse.Namespace) -> BenchReport:
    samples = approach()
    report = BenchReport("step")
    times = {kind: step_times(kind, samples, args.step_pause, args.step_samples) for kind in ControllerKind}
    hybrid_warm, hybrid_cold = times[ControllerKind.HYBRID]
    for kind, (warm, cold) in times.items():
        if kind is ControllerKind.HYBRID:
            continue
        for label, value, baseline in (("warm", warm, hybrid_warm), ("cold", cold, hybrid_cold)):
            report.figures[f"{kind.value}_{label}"] = Figure(
                value,
                "µs",
                baseline=f"hybrid step, {label}",
                baseline_value=baseline,
                target="ratio <= 2" if kind is ControllerKind.ROBUST else None,
                met=value <= 2.0 * baseline if kind is ControllerKind.ROBUST else None,
            )
    floor_warm, floor_cold = geometry_times(samples, args.step_pause, args.step_samples)
    for label, value, baseline in (("warm", floor_warm, hybrid_warm), ("cold", floor_cold, hybrid_cold)):
        report.figures[f"robust_geometry_floor_{label}"] = Figure(
            value, "µs", baseline=f"hybrid step, {label}", baseline_value=baseline
        )
    report.notes.append(
        f"the robust step's floor: its {ROBUST_NAVIGATIONS} evaluations of the navigation variables alone, "
        f"{floor_warm / hybrid_warm:.1f}× the hybrid's whole step warm, {floor_cold / hybrid_cold:.1f}× cold"
    )
    report.notes.append(
        f"{len(samples)} poses of a robust approach on paper-experiment; cold = after {args.step_pause * 1e3:.0f} ms "
        f"asleep, median of {args.step_samples}; hybrid {hybrid_warm:.1f} µs warm, {hybrid_cold:.1f} µs cold"
    )
    return report
